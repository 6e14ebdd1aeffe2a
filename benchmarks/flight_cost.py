"""What a campaign's flight costs besides its flying: the first N flights of a campaign in this
process, each row's time (``timing.row_s``: scenario, world, MPC set-up, loop, metrics) against
the loop's own wall time (``timing.wall_time_s``).

    python benchmarks/flight_cost.py CAMPAIGN [N] [--rows FILE]

``CAMPAIGN``: a built-in name or a file (e.g. ``benchmarks/campaigns/hop-12s.toml``); N
(default 40). ``--rows FILE`` writes the rows without their timings as JSON, so that two
checkouts' rows can be compared byte for byte (run it alternately with ``PYTHONPATH=OLD/src``
and ``PYTHONPATH=NEW/src``).
"""

import argparse
import json
import time

from _common import dump, header
from cadc.campaign import load_campaign
from cadc.campaign.run import fly_flight, resolve_campaign_gains, warm_kernels

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("campaign")
    ap.add_argument("flights", nargs="?", type=int, default=40)
    ap.add_argument("--rows")
    args = ap.parse_args()
    header(f"flight cost: {args.campaign}, first {args.flights} flights")
    plan = load_campaign(args.campaign, flights=args.flights)
    gains = resolve_campaign_gains(plan, list(range(args.flights)))
    warm_kernels(plan, gains, "compiled")
    rows = []
    start = time.perf_counter()
    for k in range(args.flights):
        rows += fly_flight(plan, k, gains)
    wall = time.perf_counter() - start
    row_s = sum(r["timing.row_s"] for r in rows)
    sim = sum(r.get("timing.wall_time_s", 0.0) for r in rows)
    if args.rows:
        clean = [{k: v for k, v in r.items() if not k.startswith("timing.")} for r in rows]
        with open(args.rows, "w", encoding="utf-8") as f:
            json.dump(clean, f, default=str, sort_keys=True)
    dump(
        {
            "rows": len(rows),
            "wall_s": wall,
            "row_s": row_s,
            "simulation_s": sim,
            "outside_over_simulation": (row_s - sim) / sim if sim else None,
        }
    )
