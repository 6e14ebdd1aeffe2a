"""The paper's section 6 (and cadc's smooth steps) as one job: ``cadc reproduce``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cadc.inner.synthesis.files import shipped_gains
from cadc.scenario import load_scenario
from cadc.sim.result import SimulationResult
from cadc.sim.setup import disturbance_event_times
from cadc.sim.simulator import simulate

#: summary key -> (built-in scenario, controller)
RUNS: dict[str, tuple[str, str]] = {
    "step20": ("paper-step20", "chadc"),
    "step25": ("paper-step25", "chadc"),
    "smooth-step20": ("smooth-step20", "chadc"),
    "smooth-step25": ("smooth-step25", "chadc"),
    "square-chadc": ("paper-square", "chadc"),
    "square-hinf": ("paper-square", "hinf-integral"),
    # cadc's own designs (docs/guide/fairness.md), at the gain budget of square-hinf (154)
    "square-chadc-cadc": ("paper-square", "chadc"),
    "square-hinf-cadc": ("paper-square", "hinf-integral"),
}
#: runs that fly cadc's shipped tuned designs instead of the scenario's pinned gains
CADC_DESIGN_RUNS = ("square-chadc-cadc", "square-hinf-cadc")


def run_studies(
    on_run: Callable[[str, float], None] | None = None, engine: str = "compiled"
) -> dict[str, SimulationResult]:
    """Run every study of :data:`RUNS`; ``on_run(key, fraction)`` reports progress."""
    out: dict[str, SimulationResult] = {}
    for key, (name, controller) in RUNS.items():
        scenario = load_scenario(name)

        def progress(frac: float, key: str = key) -> None:
            if on_run is not None:
                on_run(key, frac)

        gains = shipped_gains(controller) if key in CADC_DESIGN_RUNS else None
        out[key] = simulate(
            scenario,
            controller=controller,
            engine=engine,  # type: ignore[arg-type]
            progress=progress,
            gains=gains,
        )
    return out


def square_event_times() -> list[float]:
    return disturbance_event_times(load_scenario("paper-square"))


def summary(results: dict[str, SimulationResult]) -> dict[str, Any]:
    """``summary.json``: the metrics of every run under its key, plus the CHADC/baseline ratio."""
    out: dict[str, Any] = {key: r.metrics.to_dict() for key, r in results.items()}
    if "square-chadc" in results and "square-hinf" in results:
        a = results["square-chadc"].metrics["tracking_rmse_m"]
        b = results["square-hinf"].metrics["tracking_rmse_m"]
        out["comparison"] = {
            "square_tracking_rmse_ratio_chadc_over_hinf": a / b if b > 0 else float("nan"),
            "square_position_rmse_ratio_chadc_over_hinf": (
                results["square-chadc"].metrics["position_rmse_m"]
                / results["square-hinf"].metrics["position_rmse_m"]
            ),
        }
    if "square-chadc-cadc" in results and "square-hinf-cadc" in results:
        a = results["square-chadc-cadc"].metrics["tracking_rmse_m"]
        b = results["square-hinf-cadc"].metrics["tracking_rmse_m"]
        out.setdefault("comparison", {})[
            "square_tracking_rmse_ratio_cadc_designs_chadc_over_hinf"
        ] = a / b if b > 0 else float("nan")
    return out


def reproduce_figures(
    res: dict[str, SimulationResult], events: list[float]
) -> list[tuple[str, Callable[[], Any], str]]:
    """``cadc reproduce``'s figures: (file, figure drawn on demand, caption), one open at a time."""
    from cadc.report import plots
    from cadc.report.pareto import load_pareto, plot_pareto

    s20, s25 = res["step20"], res["step25"]
    sq = [res["square-chadc"], res["square-hinf"]]
    # (file, figure drawn on demand — one open at a time, caption)
    figs: list[tuple[str, Callable[[], Any], str]] = [
        (
            "fig03.png",
            lambda: plots.plot_attitude(s20, "pitch"),
            "paper fig. 3: pitch, 20 m step",
        ),
        (
            "fig04.png",
            lambda: plots.plot_attitude(s25, "pitch"),
            "paper fig. 4: pitch, 25 m step",
        ),
        (
            "fig05.png",
            lambda: plots.plot_positions([s20, s25]),
            "paper fig. 5: x, both steps",
        ),
        ("fig06.png", lambda: plots.plot_trajectory_3d(sq), "paper fig. 6: 3-D square"),
        (
            "fig07.png",
            lambda: plots.plot_trajectory_xy(sq),
            "paper fig. 7: square from above",
        ),
        (
            "fig08.png",
            lambda: plots.plot_components(sq, events),
            "paper fig. 8: x, y, z, square",
        ),
        ("fig09.png", lambda: plots.plot_inputs(sq[0]), "paper fig. 9: inputs, CHADC"),
        (
            "fig10.png",
            lambda: plots.plot_inputs(sq[1]),
            "paper fig. 10: inputs, integral H∞",
        ),
        (
            "fig11.png",
            lambda: plots.plot_disturbance_estimate(sq[0]),
            "observer vs true, square",
        ),
        (
            "fig12.png",
            lambda: plots.plot_attitude(res["smooth-step20"], "pitch"),
            "pitch, smooth 20 m step",
        ),
        (
            "fig13.png",
            lambda: plots.plot_attitude(res["smooth-step25"], "pitch"),
            "pitch, smooth 25 m step",
        ),
        (
            "pareto.png",
            lambda: plot_pareto(load_pareto()),
            "Best median tracking RMSE within a gain / noise budget",
        ),
    ]
    return figs
