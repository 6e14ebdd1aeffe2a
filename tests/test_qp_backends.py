"""The QP backends' error paths (docs/guide/paper.md): a bad name or interface, a missing package,
an
infeasible problem, a solver that raises. Each is a status or a one-line error, never a crash
in the loop."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from cadc.errors import ConfigError, SolverUnavailableError
from cadc.outer.qp import INFINITY, DaqpBackend, QpStatus, available_backends, make_backend

H = np.eye(2)
A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
LOWER = np.array([1.0, 1.0, -INFINITY])  # x1 >= 1, x2 >= 1
TIGHT = np.array([INFINITY, INFINITY, 1.0])  # x1 + x2 <= 1: infeasible with LOWER
LOOSE = np.array([INFINITY, INFINITY, 5.0])


def _without(monkeypatch, *packages):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name in packages else real(name, *a)
    )


def test_bad_names_are_config_errors():
    with pytest.raises(ConfigError, match="daqp interface must be auto, c or python, not 'rust'"):
        DaqpBackend(H, A, interface="rust")
    with pytest.raises(ConfigError, match=r"mpc\.solver: unknown QP solver 'qp-oases'"):
        make_backend("qp-oases", H, A)
    with pytest.raises(SolverUnavailableError, match="'nosuchsolver' is not installed; available:"):
        make_backend("NoSuchSolver", H, A)  # names are case-insensitive


def test_missing_packages_say_which_extra_to_install(monkeypatch):
    _without(monkeypatch, "qpsolvers", "casadi")
    with pytest.raises(SolverUnavailableError, match=r"qpsolvers: pip install 'cadc\[solvers\]'"):
        make_backend("osqp", H, A)
    with pytest.raises(SolverUnavailableError, match=r"needs CasADi: pip install 'cadc\[bench\]'"):
        make_backend("qpoases", H, A)
    assert available_backends() == ["daqp"]


def test_python_daqp_has_no_compiled_handle():
    assert DaqpBackend(H, A, interface="python").compiled_handle() is None


@pytest.mark.parametrize("name", ["quadprog", "qpoases"])
def test_infeasible_is_a_status_and_the_next_problem_is_solved(name):
    if name not in available_backends():
        pytest.skip(f"{name} not installed")
    backend = make_backend(name, H, A)
    bad = backend.solve(np.zeros(2), TIGHT, LOWER)
    assert bad.status is QpStatus.INFEASIBLE and bad.x is None and bad.detail
    good = backend.solve(np.array([-1.0, -1.0]), LOOSE, LOWER)
    assert good.status is QpStatus.OPTIMAL
    np.testing.assert_allclose(good.x, [1.0, 1.0], atol=1e-8)  # the bound holds at the optimum


def test_a_solver_that_raises_is_a_solver_error(monkeypatch):
    if "quadprog" not in available_backends():
        pytest.skip("quadprog not installed")
    backend = make_backend("quadprog", H, A)

    def boom(*args, **kwargs):
        raise ArithmeticError("matrix G is not positive definite")

    monkeypatch.setattr(backend._qps, "solve_qp", boom)
    sol = backend.solve(np.zeros(2), LOOSE, LOWER)
    assert sol.status is QpStatus.SOLVER_ERROR and sol.x is None and sol.iterations == 0
    assert sol.detail == "quadprog: matrix G is not positive definite"


def test_a_non_finite_answer_is_no_solution(monkeypatch):
    if "quadprog" not in available_backends():
        pytest.skip("quadprog not installed")
    backend = make_backend("quadprog", H, A)
    monkeypatch.setattr(backend._qps, "solve_qp", lambda *a, **k: np.array([np.nan, 1.0]))
    sol = backend.solve(np.zeros(2), LOOSE, LOWER)
    assert sol.status is QpStatus.INFEASIBLE and sol.detail == "quadprog found no solution"
    assert sol.x is None and sol.iterations == 0


#: x1 in [0.2, 1] (two-sided), x2 >= 0.5 (lower only), x1 + x2 <= 1.5 (upper only)
A3 = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
LO3 = np.array([0.2, 0.5, -INFINITY])
UP3 = np.array([1.0, INFINITY, 1.5])


@pytest.mark.parametrize("name", ["quadprog", "clarabel", "cvxopt"])
@pytest.mark.parametrize(
    ("f", "x"),
    [
        ([-3.0, 0.0], [1.0, 0.5]),  # the upper bound of x1 and the lower of x2
        ([-0.5, 2.0], [0.5, 0.5]),  # the lower of x2 alone
        ([1.0, -0.6], [0.2, 0.6]),  # the lower of x1 alone
        ([-3.0, -3.0], [0.75, 0.75]),  # the sum's upper bound alone
    ],
)
def test_qpsolvers_backends_honour_each_side_of_each_row(name, f, x):
    # min 1/2 |v|^2 + f.v: the projection of -f onto the box and half-plane, by hand
    if name not in available_backends():
        pytest.skip(f"{name} not installed")
    backend = make_backend(name, np.eye(2), A3)
    sol = backend.solve(np.array(f), UP3, LO3)
    assert sol.status is QpStatus.OPTIMAL and sol.detail == "" and sol.iterations == 0
    assert sol.x.dtype == np.float64
    np.testing.assert_allclose(sol.x, x, atol=1e-6)


def test_a_solver_without_tuned_options_is_called_with_none(monkeypatch):
    if "quadprog" not in available_backends():
        pytest.skip("quadprog not installed")
    from cadc.outer.qp import QpsolversBackend

    monkeypatch.setattr(QpsolversBackend, "_OPTIONS", {})  # as for a solver cadc does not know
    sol = make_backend("quadprog", np.eye(2), A3).solve(np.array([-3.0, -3.0]), UP3, LO3)
    assert sol.status is QpStatus.OPTIMAL
    np.testing.assert_allclose(sol.x, [0.75, 0.75], atol=1e-9)


def test_a_solvers_answer_comes_back_as_a_float_array(monkeypatch):
    if "quadprog" not in available_backends():
        pytest.skip("quadprog not installed")
    backend = make_backend("quadprog", H, A)
    monkeypatch.setattr(backend._qps, "solve_qp", lambda *a, **k: [1, 2])  # a list of ints
    sol = backend.solve(np.zeros(2), LOOSE, LOWER)
    assert sol.status is QpStatus.OPTIMAL and sol.x.dtype == np.float64
    assert sol.x.tolist() == [1.0, 2.0]
