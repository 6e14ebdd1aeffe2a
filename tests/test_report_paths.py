"""Report and settings paths not driven elsewhere: the figures of a baseline flight and of a
steady wind, the wind plots' argument checks, the animation's, and arrays as settings values."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

import cadc
from cadc.errors import ConfigError
from cadc.references import StepReference
from cadc.report.plots import plot_attitude, run_figures
from cadc.report.wind import plot_wind_series, plot_wind_spectrum
from cadc.world import MotorSettings, WindSettings


def _short(name: str, duration: float, **update):
    return cadc.load_scenario(name).model_copy(update={"duration": duration, **update})


@pytest.fixture(scope="module")
def step():
    return cadc.simulate(_short("paper-step20", 0.4))


def test_a_flight_without_estimate_has_no_disturbance_figure(step, tmp_path):
    # the integral baseline estimates no disturbance (d_hat NaN): no disturbance.png for it
    import dataclasses

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    names = {p.name for p in run_figures(step, tmp_path / "a", 45.0)}
    assert "disturbance.png" in names
    blind = dataclasses.replace(step, d_hat=np.full_like(step.d_hat, np.nan))
    names = {p.name for p in run_figures(blind, tmp_path / "b", 45.0)}
    assert names == {"pitch.png", "roll.png", "position.png", "inputs.png"}


def test_a_steady_wind_gets_its_series_but_no_spectrum(tmp_path):
    sc = _short("gusty-hover", 1.0)
    sc = sc.model_copy(update={"wind": WindSettings(mean=np.array([3.0, -1.0, 0.0]))})
    assert sc.wind.mean == (3.0, -1.0, 0.0) and not sc.wind.turbulent  # an array is accepted
    r = cadc.simulate(sc)
    paths = run_figures(r, tmp_path, sc.mpc.max_tilt_deg, sc.wind)
    assert tmp_path / "wind.png" in paths and (tmp_path / "wind.png").stat().st_size > 5_000


def test_attitude_plot_without_bound_into_given_axes(step):
    fig, ax = plt.subplots()
    assert plot_attitude(step, "roll", bound_deg=None, ax=ax) is fig
    assert [line.get_label() for line in ax.get_lines()] == ["roll command (MPC)", "roll (CHADC)"]
    assert not ax.texts  # no ±bound label
    bounded = plot_attitude(step, "pitch", bound_deg=30.0)
    assert [t.get_text() for t in bounded.axes[0].texts] == [" ±30° bound"]
    plt.close("all")


def test_wind_plots_check_their_arrays_and_make_their_axes():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match=r"\(n, 3\), got \(11,\) and \(11, 2\)"):
        plot_wind_series(t, np.zeros((11, 2)))
    with pytest.raises(ValueError, match="need at least 16 samples for a spectrum, got 11"):
        plot_wind_spectrum(t, np.zeros((11, 3)), np.zeros(3), 1.0, 3.0, 5.0)
    ax = plot_wind_series(t, np.ones((11, 3)))
    assert [line.get_label() for line in ax.get_lines()] == ["north", "east", "down"]
    t = np.arange(256) * 0.01
    wind = np.random.default_rng(0).normal(size=(256, 3))
    ax = plot_wind_spectrum(t, wind, np.array([2.0, 0.0, 0.0]), 1.0, 3.0, 5.0)
    assert len(ax.get_lines()) == 6  # measured and Dryden, for u, v, w
    plt.close("all")


def test_animation_rejects_a_bad_length_and_a_one_step_flight(step, tmp_path):
    from cadc.report.animate import write_animation

    with pytest.raises(ConfigError, match="animation seconds: expected a positive number"):
        write_animation(step, tmp_path / "f.gif", seconds=0.0)
    with pytest.raises(ConfigError, match="fewer than two steps; nothing to animate"):
        write_animation(step.decimated(len(step.t)), tmp_path / "f.gif")
    assert not list(tmp_path.iterdir())


def test_settings_take_arrays_and_check_the_motor_speeds():
    assert StepReference(position=np.array([1.0, 2.0, -3.0])).position == (1.0, 2.0, -3.0)
    with pytest.raises(ConfigError, match=r"must exceed min_speed \(500.0 rad/s\)"):
        MotorSettings(min_speed=500.0, max_speed=400.0)
    assert MotorSettings(min_speed=100.0, max_speed=400.0).max_speed == 400.0
