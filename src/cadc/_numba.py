"""The decorators of cadc's compiled code.

A compiled twin is the numba version of one equation, written in scalars with no allocation, in
the module and beside the Python function it mirrors; each has its own equivalence test. The
compiled loop (:mod:`cadc.sim.engine_numba`) only calls twins; the numpy engine only calls the
Python originals, so each engine checks the other.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

#: numba's keyword that compiles without its runtime, hence without reference counts (private,
#: but numba's own helpers use it, e.g. ``numba.cpython.unicode``); spelt once, here.
_NO_RUNTIME: dict[str, Any] = {"_nrt": False}

#: ``@twin`` compiles a function with numba (cached on disk, GIL released, strict IEEE maths),
#: inlined into its compiled callers at numba's IR level: the loop calls some twenty twins per
#: step, and real calls (the array arguments passed as flattened structs) cost a third of a step.
#: Twins allocate nothing, so they are compiled without numba's reference counting (``_nrt``):
#: where a twin is inlined into a caller that counts references, every array argument costs an
#: atomic increment and decrement per call, which made a step half as slow again.
#: After editing a twin, clear the ``__pycache__`` folders: numba's cache of a caller does not
#: notice a change in a callee it inlined.
twin = numba.njit(cache=True, fastmath=False, nogil=True, inline="always", **_NO_RUNTIME)

#: ``@steps`` compiles a loop over twins (inlined into it) without reference counting, so the
#: loop body holds no atomic operations: it may not allocate, and it writes log rows element by
#: element (a slice assignment needs the runtime). The arrays it works in come from a ``@kernel``.
steps = numba.njit(cache=True, fastmath=False, nogil=True, **_NO_RUNTIME)

#: ``@kernel`` compiles the entry point called from Python: it allocates the work arrays (this
#: needs numba's runtime) and hands them to a ``@steps`` loop in one call.
kernel = numba.njit(cache=True, fastmath=False, nogil=True)


def constant(a: Any) -> np.ndarray:
    """``a`` as the compiled code takes a constant input: C-contiguous float64 and read-only (a
    read-only view of ``a``, or of a copy where ``a`` is not contiguous float64).

    numba compiles one specialisation for each combination of read-only flags among the array
    arguments, and the step loop, which inlines every twin, takes one to two minutes to compile.
    The parameter vectors are read-only (:attr:`cadc.params.QuadrotorParams.packed`), and gains
    were read-only or not depending on where they came from, so each combination compiled a
    loop of its own: five in the test suite, eight minutes on a cold cache, with the warm-up's
    (all writeable) never used by a flight. Every constant input of the compiled loop and of
    :func:`cadc.inner.step.control_step_nb` is handed over through here, so there is one.
    """
    view = np.ascontiguousarray(a, dtype=np.float64).view()
    view.flags.writeable = False
    return view
