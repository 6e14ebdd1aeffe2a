"""DAQP's C interface (cadc.outer.daqp_c) against its Python layer, and the fused re-plan kernel."""

import gc
import importlib.metadata
import logging
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from cadc.bench.suite import replan_sequence
from cadc.errors import SolverUnavailableError
from cadc.outer import daqp_c
from cadc.outer.mpc import FlatnessMPC, MpcStatus
from cadc.outer.qp import INFINITY, DaqpBackend, QpStatus
from cadc.scenario import load_scenario

# The C interface is part of the supported configuration (daqp is pinned to the checked
# release): where it should work and does not, these tests fail rather than skip. They skip only
# without compiled code (NUMBA_DISABLE_JIT, where the Python layer is the design) or off the
# platforms DAQP's C library is loaded on (POSIX).
pytestmark = pytest.mark.skipif(
    bool(numba.config.DISABLE_JIT) or os.name != "posix",
    reason="no compiled code (NUMBA_DISABLE_JIT) or not a POSIX platform",
)


def test_c_interface_is_in_use_on_a_supported_platform():
    assert importlib.metadata.version("daqp") in daqp_c.SUPPORTED_VERSIONS, (
        "pyproject pins the DAQP release the C interface was checked against"
    )
    assert daqp_c.c_interface_available(), daqp_c.unavailable_reason()
    assert daqp_c.unavailable_reason() == ""


def test_the_python_layer_is_never_chosen_silently(monkeypatch, caplog):
    """If the C interface is unavailable, the first automatic choice of the Python layer logs
    one warning that says why (and no more)."""
    monkeypatch.setattr(daqp_c, "_LIB", None)
    monkeypatch.setattr(daqp_c, "_REASON", "daqp 9.9 is installed")
    monkeypatch.setattr(daqp_c, "_warned", False)
    H, A = np.eye(2), np.eye(2)
    with caplog.at_level(logging.WARNING, logger="cadc"):
        assert DaqpBackend(H, A).interface == "python"
        DaqpBackend(H, A)
        DaqpBackend(H, A, interface="python")  # asked for: no warning
    warnings = [r for r in caplog.records if "Python layer" in r.getMessage()]
    assert len(warnings) == 1
    assert "daqp 9.9 is installed" in warnings[0].getMessage()
    assert daqp_c.unavailable_reason() == "daqp 9.9 is installed"
    with pytest.raises(SolverUnavailableError, match=r"0\.11\.0"):
        DaqpBackend(H, A, interface="c")


def _random_qp(rng, n=6, m=14):
    R = rng.normal(size=(n, n))
    H = R @ R.T + n * np.eye(n)
    A = rng.normal(size=(m, n))
    return H, A


def test_c_interface_matches_the_python_layer_over_warm_started_solves():
    rng = np.random.default_rng(7)
    H, A = _random_qp(rng)
    lower = np.full(A.shape[0], -INFINITY)
    c, py = DaqpBackend(H, A, interface="c"), DaqpBackend(H, A, interface="python")
    assert c.interface == "c" and py.interface == "python"
    for _ in range(40):  # consecutive solves: the active set is carried over
        f = rng.normal(size=H.shape[0]) * 5.0
        upper = rng.uniform(0.0, 1.0, size=A.shape[0])
        a, b = c.solve(f, upper, lower), py.solve(f, upper, lower)
        assert a.status is QpStatus.OPTIMAL and b.status is QpStatus.OPTIMAL
        assert np.allclose(a.x, b.x, atol=1e-10) and a.iterations == b.iterations
        # independent check of optimality: primal feasible, and the KKT residual of the
        # active rows vanishes (multipliers from least squares are non-negative)
        assert (A @ a.x - upper).max() <= 1e-8
        active = np.abs(A @ a.x - upper) <= 1e-8
        lam = np.linalg.lstsq(A[active].T, -(H @ a.x + f), rcond=None)[0]
        assert lam.min(initial=0.0) >= -1e-8
        assert np.abs(H @ a.x + f + A[active].T @ lam).max() <= 1e-7


@pytest.mark.parametrize("interface", ["c", "python"])
def test_after_an_infeasible_solve_the_next_starts_cold(interface):
    rng = np.random.default_rng(11)
    H, A = _random_qp(rng, n=6, m=14)
    A[1] = -A[0]  # rows 0 and 1 bound a0 x from both sides
    lower = np.full(A.shape[0], -INFINITY)
    backend = DaqpBackend(H, A, interface=interface)
    for _ in range(5):  # build up an active set
        backend.solve(rng.normal(size=6) * 5.0, rng.uniform(0.0, 1.0, size=14), lower)
    infeasible = np.concatenate([[-1.0, -1.0], np.ones(12)])  # a0 x <= -1 and a0 x >= 1
    assert backend.solve(np.ones(6), infeasible, lower).status is QpStatus.INFEASIBLE
    f, upper = rng.normal(size=6) * 5.0, rng.uniform(0.0, 1.0, size=14)
    again = backend.solve(f, upper, lower)
    fresh = DaqpBackend(H, A, interface=interface).solve(f, upper, lower)
    assert again.status is QpStatus.OPTIMAL and np.allclose(again.x, fresh.x, atol=1e-10)
    assert again.iterations == fresh.iterations  # cold, like a fresh backend


def test_infeasible_problem_reports_and_the_next_solve_starts_afresh():
    H = np.eye(1)
    A = np.array([[1.0], [-1.0]])
    lower = np.full(2, -INFINITY)
    backend = DaqpBackend(H, A, interface="c")
    bad = backend.solve(np.zeros(1), np.array([-1.0, -1.0]), lower)  # x <= -1 and x >= 1
    assert bad.status is QpStatus.INFEASIBLE and bad.x is None
    good = backend.solve(np.array([-3.0]), np.array([1.0, 1.0]), lower)
    assert good.status is QpStatus.OPTIMAL and good.x[0] == pytest.approx(1.0)


@pytest.mark.parametrize("interface", ["c", "python"])
def test_a_failed_update_is_reported_and_the_next_problem_solved_afresh(interface):
    # upper < lower on one row: DAQP rejects the update itself
    H, A = np.eye(2), np.eye(2)
    lower = np.full(2, -1.0)
    backend = DaqpBackend(H, A, interface=interface)
    f = np.array([-1.0, 0.4])
    ok = backend.solve(f, np.array([0.5, 1.0]), lower)
    assert ok.status is QpStatus.OPTIMAL and np.allclose(ok.x, [0.5, -0.4])
    bad = backend.solve(f, np.array([-2.0, 1.0]), lower)
    assert bad.status is not QpStatus.OPTIMAL and bad.x is None
    for upper in (np.array([0.3, 1.0]), np.array([0.3, 0.1])):
        again = backend.solve(f, upper, lower)
        fresh = DaqpBackend(H, A, interface=interface).solve(f, upper, lower)
        assert again.status is QpStatus.OPTIMAL, again.detail
        assert np.allclose(again.x, fresh.x, atol=1e-12)
    assert np.allclose(again.x, [0.3, -0.4])


@pytest.mark.parametrize("interface", ["c", "python"])
def test_a_hessian_daqp_cannot_factorise_is_a_solver_error(interface):
    H, A, lower = -np.eye(3), np.eye(3), np.full(3, -INFINITY)
    backend = DaqpBackend(H, A, interface=interface)
    for _ in range(3):  # every attempt sets up again, fails again, and says so
        res = backend.solve(np.ones(3), np.ones(3), lower)
        assert res.status is QpStatus.SOLVER_ERROR and res.x is None


def test_only_optimal_and_soft_optimal_are_usable():
    assert daqp_c.ACCEPTED_FLAGS == (1, 2)
    for flag in (1, 2):
        assert DaqpBackend.qp_status(flag) is QpStatus.OPTIMAL
    assert DaqpBackend.qp_status(-1) is QpStatus.INFEASIBLE
    for flag in (3, 4, 5, -2, -4, daqp_c.SETUP_FAILED):  # 4: optimal but a row violated
        assert DaqpBackend.qp_status(flag) is QpStatus.SOLVER_ERROR


def test_the_load_time_self_test_guards_the_c_path(monkeypatch):
    assert daqp_c._self_test(daqp_c._LIB)
    monkeypatch.setattr(daqp_c, "_self_test", lambda lib: False)
    assert daqp_c._load() is None


def test_a_workspace_that_cannot_be_set_up_fails_the_self_test(monkeypatch):
    monkeypatch.setattr(daqp_c.DaqpWorkspace, "reset", lambda self: daqp_c.SETUP_FAILED)
    assert daqp_c._self_test(daqp_c._LIB) is False  # and no call into an unset workspace


def test_workspace_rejects_a_wrong_buffer_and_frees_its_memory(monkeypatch):
    H, A = _random_qp(np.random.default_rng(1))
    lower = np.full(A.shape[0], -INFINITY)
    with pytest.raises(ValueError, match="contiguous float64"):
        daqp_c.DaqpWorkspace(H, A, lower, f=np.zeros(H.shape[0] + 1))
    with pytest.raises(ValueError, match="contiguous float64"):
        daqp_c.DaqpWorkspace(H, A, lower, upper=np.zeros(2 * A.shape[0])[::2])
    freed = []
    real_free = daqp_c._free
    monkeypatch.setattr(daqp_c, "_free", lambda lib, work: freed.append(real_free(lib, work)))
    for _ in range(200):  # set up and dropped: the finalizer frees DAQP's allocations
        ws = daqp_c.DaqpWorkspace(H, A, lower)
        assert ws.ready and ws.solve(np.ones(H.shape[0]), np.ones(A.shape[0]))[0] == 1
        del ws
    gc.collect()
    assert len(freed) == 2 * 200  # once in the setup (a no-op on zeros), once when dropped
    backend = DaqpBackend(H, A)
    backend.prepare(lower)
    with pytest.raises(ValueError, match="other buffers"):
        backend.prepare(lower, f=np.zeros(H.shape[0]))


def test_without_a_supported_c_interface_the_python_layer_is_used(monkeypatch):
    monkeypatch.setattr(daqp_c, "_LIB", None)
    H, A = _random_qp(np.random.default_rng(2))
    assert DaqpBackend(H, A).interface == "python"
    with pytest.raises(SolverUnavailableError, match="C interface"):
        DaqpBackend(H, A, interface="c")
    sc = load_scenario("paper-step20")
    assert FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)._workspace is None


def test_an_unexpected_workspace_layout_falls_back_to_the_python_layer(monkeypatch):
    def unexpected(work):
        raise RuntimeError("DAQP's workspace does not hold its settings where expected")

    monkeypatch.setattr(daqp_c, "_settings_word", unexpected)
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    assert mpc._workspace is None and mpc.backend.interface == "python"
    res = mpc.step(0.0, sc.initial_state(), sc.vehicle.hover_thrust)
    assert res.status is MpcStatus.OPTIMAL


@pytest.mark.parametrize("name", ["paper-step20", "smooth-step20", "paper-square"])
def test_fused_replan_equals_the_python_daqp_path_over_a_receding_horizon(name):
    sc = load_scenario(name)
    seq = replan_sequence(sc.mpc, sc)
    fused = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    assert fused._workspace is not None
    split = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, daqp_interface="python")
    assert split._workspace is None and split.backend.interface == "python"
    reference = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, compiled=False)
    for t, sigma0 in seq:
        a, b, c = (m.solve(t, sigma0) for m in (fused, split, reference))
        assert a.status is b.status is c.status is MpcStatus.OPTIMAL
        assert a.iterations == b.iterations
        assert np.allclose(a.plan.coeffs, b.plan.coeffs, rtol=0.0, atol=1e-10)
        assert np.allclose(a.plan.coeffs, c.plan.coeffs, rtol=0.0, atol=1e-9)
        assert np.array_equal(a.plan.breaks, c.plan.breaks)


def test_fused_replan_recovers_after_a_failed_solve():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    x0, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    first = mpc.step(0.0, x0, thrust)
    sigma0 = first.plan.evaluate(1.0)[:, :3]
    expected = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference).solve(1.0, sigma0)
    # contradictory bounds on the QP rows only (the start check still passes): infeasible
    n_qp, saved = mpc._n_qp_rows, mpc._b_rows.copy()
    mpc._b_rows[:n_qp] = -1e3
    failed = mpc.step(1.0, x0, thrust)
    # the relaxed re-plan and its eased re-solve fail too: a named failure, the fallback flown
    assert failed.status is MpcStatus.EASE_FAILED and failed.fallback
    assert failed.plan is first.plan and "exitflag" in failed.detail
    assert mpc.stats.failures == 1 and mpc.stats.events[0][1] == "ease_failed"
    mpc._b_rows[:] = saved
    again = mpc.solve(1.0, sigma0)
    assert again.status is MpcStatus.OPTIMAL
    assert np.allclose(again.plan.coeffs, expected.plan.coeffs, atol=1e-10)
    # started afresh (no stale active set): the same iterations as a fresh MPC's first solve
    assert again.iterations == expected.iterations


def test_fused_replan_resets_the_workspace_once_per_failure(monkeypatch):
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    resets = []
    real_reset = mpc._workspace.reset
    monkeypatch.setattr(mpc._workspace, "reset", lambda: resets.append(real_reset()))
    first = mpc.step(0.0, sc.initial_state(), sc.vehicle.hover_thrust)
    sigma0 = first.plan.evaluate(1.0)[:, :3]
    assert resets == []
    saved = mpc._b_rows.copy()
    mpc._b_rows[: mpc._n_qp_rows] = -1e3
    assert mpc.solve(1.0, sigma0).status is MpcStatus.INFEASIBLE
    assert resets == [1]  # one setup, and it succeeded
    mpc._b_rows[:] = saved
    assert mpc.solve(1.0, sigma0).status is MpcStatus.OPTIMAL and resets == [1]


@pytest.mark.parametrize("compiled", [True, False])
def test_malformed_inputs_are_a_status(compiled):
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference, compiled=compiled)
    good = mpc.step(0.0, sc.initial_state(), sc.vehicle.hover_thrust)
    for t, sigma0, words in (
        (1.0, np.zeros((4, 2)), "shape (4, 2), expected (4, 3)"),
        (1.0, np.zeros((2, 3)), "shape (2, 3)"),
        (float("inf"), np.zeros((4, 3)), "non-finite re-plan time"),
        (1.0, np.full((4, 3), 1.7e308), "non-finite QP vectors"),  # finite, but it overflows
    ):
        res = mpc.solve(t, sigma0)
        assert res.status is MpcStatus.INVALID_INPUT and words in res.detail
        assert res.plan is good.plan and res.fallback


def test_non_finite_reference_is_a_status_on_every_path():
    sc = load_scenario("smooth-step20")

    class Broken:
        def evaluate_many(self, ts):
            return np.full((np.size(ts), 4), np.nan)

    for compiled, interface in ((True, "c"), (True, "python"), (False, "c")):
        mpc = FlatnessMPC(sc.mpc, sc.vehicle, Broken(), compiled=compiled, daqp_interface=interface)
        res = mpc.step(0.0, np.zeros(12), sc.vehicle.hover_thrust)
        assert res.status is MpcStatus.INVALID_INPUT and "reference" in res.detail
        assert np.all(np.isfinite(res.plan.coeffs))  # the hold plan


class _Reference:
    def __init__(self, inner, make):
        self.inner, self.make = inner, make

    def evaluate_many(self, ts):
        return self.make(self.inner.evaluate_many(ts))


def _raises(values):
    raise RuntimeError("no data link")


@pytest.mark.parametrize("compiled", [True, False])
def test_a_reference_that_fails_or_has_the_wrong_shape_is_a_status(compiled):
    sc = load_scenario("smooth-step20")
    x0, thrust = sc.initial_state(), sc.vehicle.hover_thrust
    for make, words in (
        (lambda v: v[:, :3], "shape"),
        (lambda v: v[:-1], "shape"),
        (_raises, "RuntimeError: no data link"),
        (lambda v: "not numbers", "the reference failed"),
    ):
        mpc = FlatnessMPC(sc.mpc, sc.vehicle, _Reference(sc.reference, make), compiled=compiled)
        res = mpc.step(0.0, x0, thrust)
        assert res.status is MpcStatus.INVALID_INPUT and words in res.detail, res.detail
        assert res.fallback and np.all(np.isfinite(res.plan.coeffs))


def test_any_real_number_is_a_re_plan_time():
    sc = load_scenario("paper-step20")
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    first = mpc.step(0.0, sc.initial_state(), sc.vehicle.hover_thrust)
    sigma0 = first.plan.evaluate(1.0)[:, :3]
    expected = mpc.solve(1.0, sigma0)
    for t in (1, np.float32(1.0), np.array(1.0), np.int64(1)):
        res = mpc.solve(t, sigma0)
        assert res.status is MpcStatus.OPTIMAL
        assert np.allclose(res.plan.coeffs, expected.plan.coeffs, atol=1e-10)
    for t in ([1.0, 2.0], "soon", None):
        assert mpc.solve(t, sigma0).status is MpcStatus.INVALID_INPUT


def test_with_numba_disabled_the_python_layer_is_used():
    # NUMBA_DISABLE_JIT runs the kernels as Python (for debugging): no C calls from them then
    code = (
        "import numpy as np\n"
        "from cadc.outer import daqp_c\n"
        "from cadc.outer.mpc import FlatnessMPC\n"
        "from cadc.scenario import load_scenario\n"
        "sc = load_scenario('paper-step20')\n"
        "m = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)\n"
        "r = m.step(0.0, np.zeros(12), sc.vehicle.hover_thrust)\n"
        "print(daqp_c.c_interface_available(), m.backend.interface, r.status.value)\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "python", "optimal"]


def test_an_unchecked_release_or_a_failed_load_is_named(monkeypatch):
    monkeypatch.setattr(daqp_c, "_REASON", daqp_c._REASON)  # restored afterwards
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.12.0")
    assert daqp_c._load() is None
    assert daqp_c._REASON == (
        "daqp 0.12.0 is installed; the C interface was checked against daqp 0.11.0"
    )
    monkeypatch.undo()
    monkeypatch.setattr(daqp_c, "_REASON", daqp_c._REASON)

    def no_library(*args, **kwargs):
        raise OSError("cannot open shared object file")

    monkeypatch.setattr(daqp_c.ctypes, "CDLL", no_library)
    assert daqp_c._load() is None
    assert daqp_c._REASON == (
        "loading DAQP's C library failed (OSError: cannot open shared object file)"
    )


def test_workspace_checks_shapes_and_needs_the_library(monkeypatch):
    lower = np.full(3, -INFINITY)
    with pytest.raises(ValueError, match=r"H \(3, 3\) and A \(3, 2\) do not fit"):
        daqp_c.DaqpWorkspace(np.eye(3), np.ones((3, 2)), lower)
    with pytest.raises(ValueError, match=r"lower has shape \(2,\), expected \(3,\)"):
        daqp_c.DaqpWorkspace(np.eye(2), np.ones((3, 2)), lower[:2])
    with pytest.raises(RuntimeError, match="settings where expected"):
        daqp_c._settings_word(np.zeros(64, dtype=np.uint8))  # no settings pointer at all
    monkeypatch.setattr(daqp_c, "_LIB", None)
    with pytest.raises(RuntimeError, match="C interface is not available"):
        daqp_c.DaqpWorkspace(np.eye(2), np.ones((3, 2)), lower)


def test_a_workspace_whose_settings_look_wrong_is_not_ready():
    H, A = _random_qp(np.random.default_rng(4))
    ws = daqp_c.DaqpWorkspace(H, A, np.full(A.shape[0], -INFINITY))
    assert ws.ready
    ws._default_primal_tol = 0.123  # DAQP's default primal tolerance is not where expected
    assert ws.reset() == daqp_c.SETUP_FAILED and not ws.ready
    assert ws.solve(np.ones(H.shape[0]), np.ones(A.shape[0])) == (daqp_c.SETUP_FAILED, 0)
