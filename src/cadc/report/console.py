"""What the command line prints: the tables of ``cadc reproduce`` and ``cadc bench``."""

from __future__ import annotations

from typing import Any

from rich.console import Console


def print_summary(out: Console, res: dict[str, Any]) -> None:
    """The table of ``cadc reproduce``."""
    from rich.table import Table

    table = Table(title="cadc reproduce")
    for col in ("run", "status", "pos RMSE m", "track RMSE m", "track max m", "ref pitch min°",
                "pitch max°", "viol", "MPC fail"):  # fmt: skip
        table.add_column(col)
    for key, r in res.items():
        m = r.metrics
        table.add_row(
            key,
            m["status"],
            f"{m['position_rmse_m']:.3f}",
            f"{m['tracking_rmse_m']:.3f}",
            f"{m['tracking_error_max_m']:.3f}",
            f"{m['reference_attitude_min_deg']['pitch']:.2f}",
            f"{m['attitude_max_deg']['pitch']:.2f}",
            f"{m['reference_constraint_violation']:.1e}",
            str(m["mpc"]["failures"]),
        )
    out.print(table)


def print_bench(out: Console, res: dict[str, Any]) -> None:
    """What ``cadc bench`` prints."""
    from rich.table import Table

    m = res["machine"]
    out.print(f"machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}", highlight=False)
    for key, title in (("mpc_replan_us", "paper configuration"),
                       ("mpc_replan_default_us", "cadc default configuration")):  # fmt: skip
        table = Table(title=f"MPC re-plan, {title} [µs]")
        for col in ("backend", "median", "p99", "vs daqp", "plan diff m"):
            table.add_column(col)
        base = res[key]["daqp"]["median"]
        for name, st in res[key].items():
            table.add_row(
                name, f"{st['median']:.1f}", f"{st['p99']:.1f}", f"{st['median'] / base:.1f}x",
                f"{st['max_plan_difference_m']:.1e}",
            )  # fmt: skip
        out.print(table)
    if "nmpc_ipopt_replan_us" in res:
        n = res["nmpc_ipopt_replan_us"]
        out.print(
            f"NMPC (CasADi multiple shooting + IPOPT) re-plan: median {n['median']:.0f} µs, "
            f"p99 {n['p99']:.0f} µs; position RMSE {n['position_rmse_m']:.3f} m vs cadc "
            f"{n['cadc_position_rmse_m']:.3f} m over {n['duration_s']:g} s; NMPC max pitch "
            f"{n['max_pitch_deg']:.1f}° (bound at the nodes only)",
            highlight=False,
        )
    i = res["inner_step_us"]
    out.print(
        f"inner-loop step: {i['median']:.2f} µs median, {i['p99']:.2f} µs p99 (compiled); "
        f"{i['python']['median']:.0f} µs (Python blocks)",
        highlight=False,
    )
    c = res.get("controller_update_us")
    if c is not None:
        out.print(
            f"Controller.update: {c['median']:.0f} µs median, {c['p99']:.0f} µs p99, "
            f"{c['mean']:.0f} µs mean with re-plans amortised (re-plan calls "
            f"{c['replan']['median']:.0f} µs median); Python blocks "
            f"{c['python']['median']:.0f} µs median",
            highlight=False,
        )
    out.print(f"closed loop paper-square: {res['closed_loop_realtime_factor']:.0f}x real time")
    if "closed_loop_windy" in res:
        w = res["closed_loop_windy"]["realtime_factor"]
        out.print(
            f"closed loop windy-square: {w:.0f}x real time "
            f"({res['ratios']['windy_over_paper_realtime']:.2f} of paper-square's)"
        )
    for row in res["scaling"]:
        out.print(
            f"scaling: {row['control_points']} control points, {row['constraint_rows']} rows: "
            f"{row['median_us']:.1f} µs median",
            highlight=False,
        )
    for name, ratio in res.get("ratios", {}).items():
        out.print(f"ratio {name}: {ratio:.1f}")
    for name, note in res.get("notes", {}).items():
        out.print(f"note: {name}: {note}", highlight=False)
