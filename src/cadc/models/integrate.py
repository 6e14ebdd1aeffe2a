"""Fixed-step fourth-order Runge-Kutta with the input held over the step."""

from __future__ import annotations

from collections.abc import Callable

from cadc._typing import FloatArray


def rk4_step(f: Callable[[FloatArray], FloatArray], x: FloatArray, dt: float) -> FloatArray:
    """One classical RK4 step of ``x_dot = f(x)``; inputs are closed over ``f`` and held.

    Parameters
    ----------
    f : callable — ``(n,) -> (n,)`` state derivative with the input already fixed
    x : (n,) ndarray — state at the start of the step
    dt : float — step [s]
    """
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
