"""Dryden turbulence and mean wind (cadc.models.wind): scales, exact discretisation, statistics."""

import itertools
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.special
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import welch

from cadc.models import wind as wm

TOL = 1e-12
finite = st.floats(-50.0, 50.0, allow_nan=False)
heights = st.floats(0.0, 500.0, allow_nan=False)
speeds = st.floats(0.05, 40.0, allow_nan=False)
lengths = st.floats(0.5, 600.0, allow_nan=False)
dts = st.floats(1e-4, 0.1, allow_nan=False)
vec = lambda n: st.lists(finite, min_size=n, max_size=n).map(np.array)  # noqa: E731


# -- scales ----------------------------------------------------------------------------------------


def test_named_intensities_are_mil_f_8785c_knots():
    assert wm.TURBULENCE_W20["light"] == pytest.approx(7.7, abs=0.05)
    assert wm.TURBULENCE_W20["moderate"] == pytest.approx(15.4, abs=0.05)
    assert wm.TURBULENCE_W20["severe"] == pytest.approx(23.2, abs=0.05)
    assert wm.TURBULENCE_W20["moderate"] == pytest.approx(30 * 1852 / 3600, rel=1e-15)


def test_low_altitude_scales_by_hand():
    # at 1000 ft the low-altitude model is isotropic: sigma_u = sigma_w, L_u = L_w = 1000 ft
    s = wm.dryden_parameters(1000 * wm.FT, 15.0)
    np.testing.assert_allclose(s, [1.5, 1.5, 1.5, 304.8, 304.8, 304.8], rtol=1e-12)
    # 100 ft by hand: base = 0.177 + 0.0823
    h, base = 100.0, 0.177 + 0.0823
    s = wm.dryden_parameters(h * wm.FT, 10.0)
    np.testing.assert_allclose(
        s, [1 / base**0.4, 1 / base**0.4, 1.0, *(2 * [h / base**1.2 * wm.FT]), h * wm.FT]
    )


def test_height_is_floored_at_10_ft_and_capped_at_1000_ft():
    np.testing.assert_array_equal(wm.dryden_parameters(-3.0, 5.0), wm.dryden_parameters(3.048, 5.0))
    np.testing.assert_array_equal(
        wm.dryden_parameters(1e4, 5.0), wm.dryden_parameters(1000 * wm.FT, 5.0)
    )


def test_integer_mean_wind_gives_float_wind():
    for shear in (False, True):
        w = wm.mean_wind_at(np.array([3, 4, 0]), 20 * wm.FT, shear)
        assert w.dtype == np.float64
        np.testing.assert_allclose(w, [3.0, 4.0, 0.0], rtol=1e-14)


def test_log_shear_profile():
    m = np.array([4.0, -3.0, 0.0])
    np.testing.assert_allclose(wm.mean_wind_at(m, 20 * wm.FT, True), m, rtol=1e-14)
    assert np.linalg.norm(wm.mean_wind_at(m, 100.0, True)) > 5.0
    np.testing.assert_array_equal(wm.mean_wind_at(m, 100.0, False), m)


def test_airspeed_floor():
    assert wm.wind_airspeed(np.zeros(3), np.zeros(3), 1.0) == 1.0
    assert wm.wind_airspeed(np.array([3.0, 4.0, 0.0]), np.zeros(3), 1.0) == 5.0


def test_analytic_spectra_integrate_to_sigma_squared():
    f = np.logspace(-6, 5, 400_001)
    for axis in "uvw":
        P = wm.dryden_psd(f, 2.0, 30.0, 5.0, axis)
        assert np.trapezoid(P, f) == pytest.approx(4.0, rel=2e-3)


# -- exact discretisation --------------------------------------------------------------------------


def _continuous(axis: str, b: float):
    """Normalised continuous filter (A, B): stationary covariance I."""
    if axis == "u":
        return np.array([[-b]]), np.array([[math.sqrt(2 * b)]])
    A = np.array([[0.0, 1.0], [-(b**2), -2 * b]])
    D = np.diag([1 / (2 * b**1.5), 1 / (2 * b**0.5)])
    return np.linalg.solve(D, A @ D), np.linalg.solve(D, np.array([[0.0], [1.0]]))


@pytest.mark.parametrize("x", [1e-4, 3e-2, 0.7, 5.0])
def test_step_is_the_exact_zero_order_discretisation(x):
    """Phi = expm(A dt), Q = Van Loan's integral of the continuous noise over the step."""
    dt, V = 0.01, 10.0
    L = V * dt / x
    for axis, rows in (("u", [0]), ("v", [1, 2])):
        A, B = _continuous(axis, V / L)
        n = A.shape[0]
        np.testing.assert_allclose(
            scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T), np.eye(n), atol=1e-9
        )
        M = scipy.linalg.expm(np.block([[-A, B @ B.T], [np.zeros((n, n)), A.T]]) * dt)
        Phi = M[n:, n:].T
        Q = Phi @ M[:n, n:]
        # the filter's own matrices, read off by stepping unit vectors with zero / unit noise
        lens = np.array([L, L, L])
        Phi_f = np.column_stack(
            [wm.dryden_step(np.eye(5)[j], np.zeros(5), lens, V, dt)[rows] for j in rows]
        )
        Lc = np.column_stack(
            [wm.dryden_step(np.zeros(5), np.eye(5)[j], lens, V, dt)[rows] for j in rows]
        )
        np.testing.assert_allclose(Phi_f, Phi, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(Lc @ Lc.T, Q, rtol=1e-7, atol=1e-15)
        np.testing.assert_allclose(Phi @ Phi.T + Q, np.eye(n), atol=1e-10)


@pytest.mark.parametrize("y", [0.0, 1e-6, 1e-3, 0.2, 0.999, 1.0, 1.5, 8.0, 60.0])
def test_p3_and_its_twin_are_the_regularised_gamma(y):
    """``_p3(y) = P(3, y)`` (scipy's regularised lower incomplete gamma) on both sides of its
    switch at y = 1, the series to full relative precision; the twin agrees bit for bit."""
    want = scipy.special.gammainc(3, y)
    assert wm._p3(y) == pytest.approx(want, rel=1e-14, abs=0.0)
    assert wm._p3_nb(y) == wm._p3(y)


def test_a_step_of_zero_length_keeps_the_state_and_ignores_the_noise():
    z, xi, lens = np.arange(1.0, 6.0), np.full(5, 7.0), np.array([30.0, 20.0, 5.0])
    for V, dt in ((10.0, 0.0), (0.0, 0.01)):
        np.testing.assert_array_equal(wm.dryden_step(z, xi, lens, V, dt), z)
        np.testing.assert_array_equal(wm.dryden_step_nb(z, xi, lens, V, dt, np.empty(5)), z)


# -- twins -----------------------------------------------------------------------------------------


@settings(deadline=None)
@given(h=heights, w20=st.floats(0.0, 30.0))
def test_parameters_twin(h, w20):
    np.testing.assert_allclose(
        wm.dryden_parameters_nb(h, w20, np.empty(6)),
        wm.dryden_parameters(h, w20),
        rtol=TOL,
        atol=TOL,
    )


@settings(deadline=None)
@given(m=vec(3), h=heights, shear=st.booleans(), v=vec(3), floor=st.floats(0.1, 3.0))
def test_mean_wind_and_airspeed_twins(m, h, shear, v, floor):
    np.testing.assert_allclose(
        wm.mean_wind_at_nb(m, h, shear, np.empty(3)),
        wm.mean_wind_at(m, h, shear),
        rtol=TOL,
        atol=TOL,
    )
    assert wm.wind_airspeed_nb(v, m, floor) == pytest.approx(
        wm.wind_airspeed(v, m, floor), rel=TOL, abs=TOL
    )


@settings(deadline=None)
@given(z=vec(5), xi=vec(5), L=st.lists(lengths, min_size=3, max_size=3), V=speeds, dt=dts)
def test_step_twin(z, xi, L, V, dt):
    L = np.array(L)
    np.testing.assert_allclose(
        wm.dryden_step_nb(z, xi, L, V, dt, np.empty(5)),
        wm.dryden_step(z, xi, L, V, dt),
        rtol=TOL,
        atol=TOL,
    )


@settings(deadline=None)
@given(z=vec(5), s=st.lists(st.floats(0, 10), min_size=3, max_size=3), m=vec(3))
def test_output_twin(z, s, m):
    s = np.array(s)
    np.testing.assert_allclose(
        wm.turbulence_ned_nb(z, s, m, np.empty(3)), wm.turbulence_ned(z, s, m), rtol=TOL, atol=TOL
    )


def test_output_is_in_mean_wind_axes():
    z = np.array([1.0, 0.0, 0.0, 0.0, 0.0])  # longitudinal only
    s = np.array([2.0, 2.0, 1.0])
    np.testing.assert_allclose(wm.turbulence_ned(z, s, np.array([0.0, 3.0, 0.0])), [0, 2, 0])
    np.testing.assert_allclose(wm.turbulence_ned(z, s, np.zeros(3)), [2, 0, 0])


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32), dt=dts, V=speeds)
def test_series_twin(seed, dt, V):
    n = 200
    noise = wm.turbulence_noise(np.random.default_rng(seed), n)
    h = np.linspace(0.0, 30.0, n)
    Vs = np.full(n, V)
    m = np.array([3.0, 1.0, 0.0])
    np.testing.assert_allclose(
        wm.dryden_series_nb(noise, dt, h, Vs, 15.4, m),
        wm.dryden_series(noise, dt, h, Vs, 15.4, m),
        rtol=1e-11,
        atol=1e-12,
    )


def test_series_of_integer_inputs_are_the_series_of_their_floats():
    n = 30
    rng = np.random.default_rng(5)
    noise, h, Vs = rng.integers(-2, 3, (n + 1, 5)), rng.integers(0, 40, n), rng.integers(1, 9, n)
    m = np.array([3, -1, 0])
    floats = (noise.astype(float), 0.05, h.astype(float), Vs.astype(float), 15.0, 1.0 * m)
    want = wm.dryden_series(*floats)
    assert np.abs(want).max() > 0.5
    for series in (wm.dryden_series, wm.dryden_series_nb):
        np.testing.assert_allclose(series(noise, 0.05, h, Vs, 15, m), want, rtol=1e-12, atol=1e-13)


# -- statistics (what it must show) ----------------------------------------------------------------

H, V = 3.0, 20.0  # at the 10 ft floor, 20 m/s: short correlation times, so a long sample is cheap


def _series(dt: float, n: int, seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    noise = wm.turbulence_noise(np.random.default_rng(seed), n)
    w20 = wm.TURBULENCE_W20["moderate"]
    y = wm.dryden_series_nb(noise, dt, np.full(n, H), np.full(n, V), w20, np.zeros(3))
    return y, wm.dryden_parameters(H, w20)


@pytest.mark.parametrize(("dt", "n"), [(0.001, 3_000_000), (0.02, 300_000)])
def test_rms_is_sigma_for_any_dt(dt, n):
    """RMS within 5 % of sigma over 3000 s (6000 s at dt = 20 ms); about 2600 u timescales."""
    y, par = _series(dt, n)
    rms = np.sqrt(np.mean(y**2, axis=0))
    np.testing.assert_allclose(rms / par[:3], 1.0, atol=0.05)


def test_rms_follows_sigma_along_a_changing_height_and_airspeed():
    dt, n = 0.005, 600_000
    k = np.arange(n)
    h = 3.0 + 60.0 * (0.5 + 0.5 * np.sin(2 * np.pi * k / 40_000))
    Vs = 5.0 + 15.0 * (0.5 + 0.5 * np.cos(2 * np.pi * k / 70_000))
    noise = wm.turbulence_noise(np.random.default_rng(5), n)
    y = wm.dryden_series_nb(noise, dt, h, Vs, 15.4, np.array([1.0, 0.0, 0.0]))
    sig = np.array([wm.dryden_parameters(hk, 15.4)[:3] for hk in h[::100]])
    normalised = y[::100] / sig
    np.testing.assert_allclose(np.sqrt(np.mean(normalised**2, axis=0)), 1.0, atol=0.05)


@pytest.mark.parametrize(("dt", "n"), [(0.001, 3_000_000), (0.02, 300_000)])
def test_welch_psd_matches_dryden_over_a_decade(dt, n):
    """Welch PSD within a factor 1.5 of the analytic spectrum from f_c / 3 to 3.3 f_c, in
    log-spaced bands (6 per decade) so each point averages several Welch bins."""
    y, par = _series(dt, n)
    fc_low = V / par[3] / (2 * np.pi)  # the lowest corner: u
    nperseg = 2 ** math.ceil(math.log2(30 * fc_low**-1 / dt))  # resolution < f_c / 30
    for i, axis in enumerate("uvw"):
        f, P = welch(y[:, i], fs=1.0 / dt, nperseg=nperseg)
        A = wm.dryden_psd(f, par[i], par[3 + i], V, axis)
        fc = V / par[3 + i] / (2 * np.pi)
        edges = np.logspace(np.log10(fc / 3), np.log10(fc * 10 / 3), 7)
        for lo, hi in itertools.pairwise(edges):
            band = (f >= lo) & (f < hi)
            assert band.sum() >= 2, (axis, lo, hi)
            ratio = P[band].mean() / A[band].mean()
            assert 1 / 1.5 < ratio < 1.5, (axis, lo, ratio)


def test_initial_state_is_stationary():
    """Sample 0 of many independent series already has variance sigma^2 (no transient)."""
    rng = np.random.default_rng(3)
    first = np.array(
        [
            wm.dryden_series(
                wm.turbulence_noise(rng, 1), 0.001, np.full(1, H), np.full(1, V), 10.0, np.zeros(3)
            )[0]
            for _ in range(4000)
        ]
    )
    par = wm.dryden_parameters(H, 10.0)
    np.testing.assert_allclose(first.std(axis=0) / par[:3], 1.0, atol=0.05)


def test_wind_figure_draws_headless():
    import matplotlib

    matplotlib.use("Agg")
    from cadc.report.wind import wind_figure

    n, dt = 20_000, 0.01
    mean = np.array([4.0, 0.0, 0.0])
    y = wm.dryden_series_nb(
        wm.turbulence_noise(np.random.default_rng(0), n),
        dt,
        np.full(n, 5.0),
        np.full(n, 4.0),
        15.4,
        mean,
    )
    fig = wind_figure(np.arange(n) * dt, y + mean, mean, 15.4, 5.0, 4.0)
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == 6


def test_bad_psd_axis_and_series_shapes_are_named():
    with pytest.raises(ValueError, match="axis: expected 'u', 'v' or 'w', got 'x'"):
        wm.dryden_psd(np.array([1.0]), 2.0, 30.0, 5.0, "x")
    noise = wm.turbulence_noise(np.random.default_rng(0), 10)
    ok = np.full(10, 5.0)
    for series in (wm.dryden_series, wm.dryden_series_nb):
        with pytest.raises(ValueError, match=r"noise: expected \(n \+ 1, 5\), got \(11, 4\)"):
            series(noise[:, :4], 0.01, ok, ok, 15.4, np.zeros(3))
        with pytest.raises(ValueError, match=r"airspeeds: expected \(10,\) to match noise, got"):
            series(noise, 0.01, ok, ok[:9], 15.4, np.zeros(3))
        with pytest.raises(ValueError, match=r"^heights: expected \(10,\) to match noise, got"):
            series(noise, 0.01, ok[:9], ok, 15.4, np.zeros(3))
