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


def test_summary_page_with_runs_only_or_without_runs(tmp_path):
    from cadc.report.html import write_summary_report

    runs = {"step": {"status": "completed", "mpc": {"failures": 0}}}
    page = write_summary_report([], runs, tmp_path / "a.html", title="T <x>").read_text()
    assert "<h1>T &lt;x&gt;</h1>" in page and '<table class="metrics">' in page
    assert "<th>mpc.failures</th>" in page and "<pre>" not in page
    other = write_summary_report([], {"wall_time_s": 12.5}, tmp_path / "b.html").read_text()
    assert '<table class="metrics">' not in other
    assert "<pre>" in other and "wall_time_s" in other and "12.5" in other


def test_bench_print_leaves_out_what_was_not_measured():
    from rich.console import Console

    from cadc.report.console import print_bench

    stat = {"median": 10.0, "p99": 12.0, "max_plan_difference_m": 0.0}
    res = {
        "machine": {"cpu": "test cpu", "cores": 2, "python": "3.11"},
        "mpc_replan_us": {"daqp": stat, "osqp": {**stat, "median": 30.0}},
        "mpc_replan_default_us": {"daqp": stat},
        "inner_step_us": {"median": 1.5, "p99": 2.0, "python": {"median": 40.0}},
        "closed_loop_realtime_factor": 90.0,
        "scaling": [{"control_points": 8, "constraint_rows": 100, "median_us": 20.0}],
        "notes": {"nmpc": "CasADi missing: not measured"},
    }
    out = Console(record=True, width=200)
    print_bench(out, res)
    text = out.export_text()
    assert "test cpu, 2 cores" in text and "3.0x" in text  # osqp against daqp
    assert "closed loop paper-square: 90x real time" in text
    assert "note: nmpc: CasADi missing: not measured" in text
    for absent in ("NMPC (CasADi", "Controller.update", "windy-square", "ratio "):
        assert absent not in text
