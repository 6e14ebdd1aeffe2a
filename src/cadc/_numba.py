"""The decorator of cadc's compiled twins.

A compiled twin is the numba version of one equation, written in scalars with no allocation, in
the module and beside the Python function it mirrors; each has its own equivalence test. The
compiled loop (:mod:`cadc.sim.engine_numba`) only calls twins; the numpy engine only calls the
Python originals, so each engine checks the other.
"""

from __future__ import annotations

import numba

#: ``@twin`` compiles a function with numba (cached on disk, GIL released, strict IEEE maths),
#: inlined into its compiled callers at numba's IR level: the loop calls some twenty twins per
#: step, and real calls (argument structs, reference counts of the arrays) doubled its cost.
#: After editing a twin, clear the ``__pycache__`` folders: numba's cache of a caller does not
#: notice a change in a callee it inlined.
twin = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
