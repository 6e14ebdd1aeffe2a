"""DAQP's C interface, for compiled callers: set up once, then update and re-solve in place.

The ``daqp`` Python package is a thin Cython layer over DAQP's C library and exports the C
symbols. Calling them from numba code (the re-plan kernel of :mod:`cadc.outer.mpc`) skips the
Python layer's argument handling, result copies and info dictionary, which cost more than the
warm-started solve itself on the MPC's QP. The problem struct and the result struct below mirror
DAQP 0.11's ``types.h`` and ``api.h``; the workspace is treated as opaque memory (DAQP fills
it), so only those two small structs have to match. Other DAQP versions use the Python layer
(:func:`c_interface_available` is False), which gives the same answers.

A :class:`DaqpWorkspace` owns every array DAQP points to: write the new cost ``f`` and upper
bounds ``upper`` into its arrays and call :func:`solve_warm`; ``x`` holds the solution.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import logging
import os
import weakref
from typing import Any

import numba
import numpy as np
from numba import types

from cadc._typing import FloatArray
from cadc.errors import ShapeError

#: DAQP releases whose C structs match the ones below (checked against their headers); any
#: other release, even a patch release, uses the Python layer until it is checked
SUPPORTED_VERSIONS = ("0.11.0",)
#: bytes kept for DAQP's workspace struct (328 in 0.11): opaque, zeroed, filled by DAQP
WORKSPACE_BYTES = 4096
#: update masks of ``daqp_update_ldp`` (constants.h): linear cost, bounds
UPDATE_V, UPDATE_D = 4, 8
#: DAQP's exit flags that mean a usable solution: optimal, soft optimal
ACCEPTED_FLAGS = (1, 2)
#: the flag cadc reports for a solve on a workspace whose setup failed
SETUP_FAILED = -1000
#: DAQP's bound for an absent constraint
INFINITY = 1e30

_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)


class _Problem(ctypes.Structure):
    """``DAQPProblem``: min 1/2 x'Hx + f'x s.t. blower <= A x <= bupper (ms simple bounds)."""

    _fields_ = (
        ("n", ctypes.c_int),
        ("m", ctypes.c_int),
        ("ms", ctypes.c_int),
        ("H", _double_p),
        ("f", _double_p),
        ("A", _double_p),
        ("bupper", _double_p),
        ("blower", _double_p),
        ("sense", _int_p),
        ("break_points", _int_p),
        ("nh", ctypes.c_int),
        ("problem_type", ctypes.c_int),
    )


class _Result(ctypes.Structure):
    """``DAQPResult``: the solver writes x and lam into the caller's arrays."""

    _fields_ = (
        ("x", _double_p),
        ("lam", _double_p),
        ("fval", ctypes.c_double),
        ("soft_slack", ctypes.c_double),
        ("exitflag", ctypes.c_int),
        ("iter", ctypes.c_int),
        ("nodes", ctypes.c_int),
        ("solve_time", ctypes.c_double),
        ("setup_time", ctypes.c_double),
    )


#: positions of exitflag and iter in the result struct read as int32 (passed to compiled code as
#: data, so that a kernel cached in another module never holds a stale layout)
RESULT_FLAG_AT = _Result.exitflag.offset // 4
RESULT_ITER_AT = _Result.iter.offset // 4

# numba calls the C functions under private names bound to the addresses in DAQP's library
# (another DAQP in the process, such as CasADi's plugin, cannot be picked up by name)
_update_ldp = types.ExternalFunction(
    "cadc_daqp_update_ldp", types.intc(types.intc, types.intp, types.intp)
)
_solve = types.ExternalFunction("cadc_daqp_solve", types.void(types.intp, types.intp))


def _load() -> ctypes.CDLL | None:
    """DAQP's shared library with its functions bound for numba; None if unsupported or if
    a solve through it disagrees with DAQP's Python layer (never raises)."""
    global _REASON
    if numba.config.DISABLE_JIT:  # type: ignore[attr-defined]  # no compiled code to call C
        _REASON = "NUMBA_DISABLE_JIT is set (no compiled code to call C from)"
        return None
    try:
        import daqp

        version = importlib.metadata.version("daqp")
        if version not in SUPPORTED_VERSIONS:
            _REASON = f"daqp {version} is installed; the C interface was checked against daqp " + (
                " or ".join(SUPPORTED_VERSIONS)
            )
            return None
        lib = ctypes.CDLL(daqp.__file__)
        voidp, c_int = ctypes.c_void_p, ctypes.c_int
        signatures = {
            "setup_daqp": ((voidp, voidp, voidp), c_int),
            "daqp_update_ldp": ((c_int, voidp, voidp), c_int),
            "daqp_solve": ((voidp, voidp), None),
            "allocate_daqp_settings": ((voidp,), None),
            "free_daqp_workspace": ((voidp,), None),
            "free_daqp_ldp": ((voidp,), None),
            "daqp_default_settings": ((voidp,), None),
        }
        for name, (argtypes, restype) in signatures.items():
            function = getattr(lib, name)
            function.argtypes, function.restype = argtypes, restype
        if not _self_test(lib):
            _REASON = "a solve through the C interface disagreed with DAQP's Python layer"
            return None
        from llvmlite import binding

        for name in ("daqp_update_ldp", "daqp_solve"):
            binding.add_symbol("cadc_" + name, ctypes.cast(getattr(lib, name), voidp).value)
    except Exception as exc:  # any surprise here means: use DAQP's Python layer
        _REASON = f"loading DAQP's C library failed ({type(exc).__name__}: {exc})"
        return None
    return lib


def _self_test(lib: ctypes.CDLL) -> bool:
    """Solve a small QP twice (cold, then warm after new vectors) through the C structs, with
    ctypes calls only, and compare x, exit flag and iterations with DAQP's Python layer."""
    import daqp

    rng = np.random.default_rng(20261212)
    n, m = 4, 9
    R = rng.normal(size=(n, n))
    H = R @ R.T + n * np.eye(n)
    A = rng.normal(size=(m, n))
    lower = np.full(m, -INFINITY)
    try:
        workspace = DaqpWorkspace(H, A, lower, lib=lib)
        if not workspace.ready:
            return False
        model = daqp.Model()
        for k in range(2):
            f = rng.normal(size=n) * 4.0
            upper = rng.uniform(0.0, 1.0, size=m)
            workspace.f[:] = f
            workspace.upper[:] = upper
            lib.daqp_update_ldp(UPDATE_V | UPDATE_D, *workspace.addresses[:2].tolist())
            lib.daqp_solve(int(workspace.addresses[2]), int(workspace.addresses[0]))
            flag = workspace.result_ints[RESULT_FLAG_AT]
            iterations = workspace.result_ints[RESULT_ITER_AT]
            if k == 0:
                model.setup(H, f, A, upper, lower)
                model.settings = {"primal_tol": 1e-9}
            else:
                model.update(f=f, bupper=upper)
            x_ref, _, flag_ref, info = model.solve()
            if (
                flag != flag_ref
                or iterations != info["iterations"]
                or not np.allclose(workspace.x, x_ref, rtol=0.0, atol=1e-10)
            ):
                return False
    except Exception:  # a surprise is a failed test
        return False
    return True


# The fused re-plan kernel of cadc.outer.mpc (cached) compiles solve_warm and the two external
# functions into itself, and numba's cache does not notice edits to this file there: after
# changing them, clear the numba caches (src/cadc/__pycache__/*.nbi, *.nbc). The result layout
# and the accepted exit flags are passed as data, so they cannot go stale that way.
@numba.njit(cache=True, nogil=True)
def solve_warm(addresses, result_ints, flag_at, iter_at):  # pragma: no cover
    """Refresh DAQP's LDP after new ``f`` and upper bounds and re-solve from the last active
    set. ``addresses`` = (workspace, problem, result); ``flag_at``, ``iter_at``: positions of
    the exit flag and the iteration count in ``result_ints``. Returns (exit flag, iterations).
    """
    flag = _update_ldp(UPDATE_V | UPDATE_D, addresses[0], addresses[1])
    if flag < 0:
        return flag, 0
    _solve(addresses[2], addresses[0])
    return result_ints[flag_at], result_ints[iter_at]


class DaqpWorkspace:
    """One DAQP problem with fixed ``H``, ``A`` and lower bounds, solved in place.

    ``f`` (n,) and ``upper`` (m,) are the arrays DAQP reads (the caller's, if given: float64,
    contiguous, kept alive here, and filled with 0 and +inf at the start); ``x`` (n,) the one
    it writes. ``addresses`` and ``result_ints`` are what :func:`solve_warm` needs; call it only
    while ``ready`` (the last setup succeeded). The workspace is always set up from a neutral
    problem (zero cost, no active row), so a setup can fail only for an ``H`` DAQP cannot
    factorise, and the data of a failed solve cannot make the next setup fail.

    Raises ``RuntimeError`` when DAQP's workspace does not look as expected (callers then use
    DAQP's Python layer).
    """

    def __init__(
        self,
        H: FloatArray,
        A: FloatArray,
        lower: FloatArray,
        primal_tol: float = 1e-9,
        f: FloatArray | None = None,
        upper: FloatArray | None = None,
        lib: ctypes.CDLL | None = None,
    ) -> None:
        lib = lib if lib is not None else _LIB
        if lib is None:
            raise RuntimeError("DAQP's C interface is not available (see c_interface_available)")
        self._lib = lib
        self._primal_tol = primal_tol
        self.H = np.ascontiguousarray(H, dtype=np.float64)
        self.A = np.ascontiguousarray(A, dtype=np.float64)
        self.lower = np.ascontiguousarray(lower, dtype=np.float64).copy()
        if self.A.ndim != 2 or self.H.shape != (self.A.shape[1],) * 2:
            raise ShapeError(f"H {self.H.shape} and A {self.A.shape} do not fit (n, n), (m, n)")
        m, n = self.A.shape
        if self.lower.shape != (m,):
            raise ShapeError(f"lower has shape {self.lower.shape}, expected ({m},)")
        # the caller may hand in its own buffers (a compiled kernel writes them directly)
        self.f = _buffer(f, n, 0.0)
        self.upper = _buffer(upper, m, INFINITY)
        self.x = np.zeros(n)
        self.lam = np.zeros(m)
        self._sense = np.zeros(m, dtype=np.intc)
        self._work = np.zeros(WORKSPACE_BYTES, dtype=np.uint8)

        def ptr(a: np.ndarray[Any, Any], kind: Any = _double_p) -> Any:
            return a.ctypes.data_as(kind)

        self._problem = _Problem(
            n, m, 0, ptr(self.H), ptr(self.f), ptr(self.A), ptr(self.upper),
            ptr(self.lower), ptr(self._sense, _int_p), None, 0, 0,
        )  # fmt: skip
        # the neutral problem every setup starts from; the first update switches DAQP to the
        # real one (daqp_update_ldp takes the problem it is given)
        self._neutral_f, self._neutral_bounds = np.zeros(n), np.full(m, INFINITY)
        self._neutral_lower = -self._neutral_bounds
        self._neutral = _Problem(
            n, m, 0, ptr(self.H), ptr(self._neutral_f), ptr(self.A), ptr(self._neutral_bounds),
            ptr(self._neutral_lower), ptr(self._sense, _int_p), None, 0, 0,
        )  # fmt: skip
        self._result = _Result(ptr(self.x), ptr(self.lam))
        #: the result struct read as int32 (exit flag, iterations), for compiled code
        self.result_ints = np.frombuffer(memoryview(self._result), dtype=np.int32)
        problem = ctypes.addressof(self._problem)
        self.addresses = np.array(
            [self._work.ctypes.data, problem, ctypes.addressof(self._result)], dtype=np.intp
        )
        self._finalizer = weakref.finalize(self, _free, lib, self._work)
        # where DAQP keeps its settings pointer: the one word allocate_daqp_settings sets
        lib.allocate_daqp_settings(self._work.ctypes.data)
        self._settings_word = _settings_word(self._work)
        defaults = ctypes.create_string_buffer(1024)  # larger than DAQPSettings (136 bytes)
        lib.daqp_default_settings(defaults)
        self._default_primal_tol = ctypes.c_double.from_buffer(defaults).value  # first field
        self.ready = False
        self.reset()

    def reset(self) -> int:
        """(Re)build the workspace from the neutral problem (no active set); DAQP's setup flag.
        Never raises: a workspace that does not look as expected is not ``ready``."""
        lib, work = self._lib, self._work.ctypes.data
        _free(lib, self._work)  # a no-op on a zeroed workspace
        self._work[:] = 0
        self.ready = False
        lib.allocate_daqp_settings(work)
        settings = int(self._work.view(np.uint64)[self._settings_word])
        if settings == 0:
            return SETUP_FAILED
        primal_tol = ctypes.c_double.from_address(settings)
        if primal_tol.value != self._default_primal_tol:
            return SETUP_FAILED
        primal_tol.value = self._primal_tol
        setup_time = ctypes.c_double()
        flag = int(lib.setup_daqp(ctypes.byref(self._neutral), work, ctypes.byref(setup_time)))
        self.ready = flag >= 0
        if not self.ready and _libc_free is not None:
            # a failed setup drops, without freeing, settings it did not allocate itself
            _libc_free(settings)
        return flag

    @property
    def solve_time(self) -> float:
        """[s] DAQP's own clock of its last solve (its result's ``solve_time``: the active-set
        iterations, without the update of its factorisation for the new vectors)."""
        return float(self._result.solve_time)

    def solve(self, f: FloatArray, upper: FloatArray) -> tuple[int, int]:
        """Copy ``f`` and ``upper`` in, re-solve warm; (exit flag, iterations)."""
        self.f[:] = f
        self.upper[:] = upper
        if not self.ready or _LIB is None:  # compiled code calls DAQP only once it is bound
            return SETUP_FAILED, 0
        flag, iterations = solve_warm(
            self.addresses, self.result_ints, RESULT_FLAG_AT, RESULT_ITER_AT
        )
        return int(flag), int(iterations)


def _buffer(given: FloatArray | None, size: int, fill: float) -> FloatArray:
    if given is None:
        return np.full(size, fill)
    if given.shape != (size,) or given.dtype != np.float64 or not given.flags.c_contiguous:
        raise ValueError(f"a DAQP buffer must be a contiguous float64 array of {size} values")
    given[:] = fill
    return given


def _settings_word(work: np.ndarray[Any, Any]) -> int:
    """Index of the settings pointer in a zeroed workspace where only the settings were
    allocated: the one non-zero word (so nothing depends on the workspace struct's layout)."""
    words = np.nonzero(work.view(np.uint64))[0]
    if words.size != 1:
        raise RuntimeError("DAQP's workspace does not hold its settings where expected")
    return int(words[0])


def _c_free() -> Any:
    if os.name != "posix":
        return None
    try:
        free = ctypes.CDLL(None).free  # the C library's, which DAQP's malloc pairs with
    except (OSError, AttributeError, TypeError):
        return None
    free.argtypes, free.restype = (ctypes.c_void_p,), None
    return free


_libc_free = _c_free()


def _free(lib: ctypes.CDLL, work: np.ndarray[Any, Any]) -> None:
    lib.free_daqp_workspace(work.ctypes.data)
    lib.free_daqp_ldp(work.ctypes.data)


#: why the C interface is not used ("" when it is)
_REASON = ""
_LIB = _load()
_warned = False


def c_interface_available() -> bool:
    """True when the installed DAQP's C structs are the ones this module mirrors (its version
    is a checked one, and a solve through them agrees with DAQP's Python layer)."""
    return _LIB is not None


def unavailable_reason() -> str:
    """Why :func:`c_interface_available` is False ("" when it is True)."""
    return "" if _LIB is not None else _REASON


def warn_python_layer() -> None:
    """Log once per process that re-plans go through DAQP's slower Python layer, and why."""
    global _warned
    if _LIB is not None or _warned:
        return
    _warned = True
    logging.getLogger("cadc").warning(
        "DAQP's C interface is not used: %s; re-plans go through DAQP's Python layer (same "
        "answers, about twice the time). pip install 'daqp==%s' restores it.",
        _REASON,
        SUPPORTED_VERSIONS[0],
    )
