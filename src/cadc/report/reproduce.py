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
    # cadc's own designs (SPEC §11, `cadc tune`), at the gain budget of square-hinf (154)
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
