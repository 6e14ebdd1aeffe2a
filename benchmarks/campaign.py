"""Campaign throughput: wall time against the flights' own simulation time, 1 vs 2 workers.

Flies the first FLIGHTS flights of the built-in `robustness-square` (45 s paper square, both
controllers per flight) once in this process (--workers 1) and once on a local Dask cluster of 2
worker processes (--workers 2). The gains are synthesised before the clock starts (the client
does it once per campaign; here it is shared by both runs). Reported per run: the wall time
(cluster start, warm-up and writing the parts included), the sum of the flights' own times
(`timing.row_s`: scenario, MPC set-up, closed loop, metrics) and the ratio
wall / (sum / workers), which the issue bounds by 1.15; and the 2-vs-1 speed-up.

    python benchmarks/campaign.py [FLIGHTS] [CAMPAIGN]   # default 200 of robustness-square

``CAMPAIGN``: a built-in name or a file, e.g. ``benchmarks/campaigns/hop-12s.toml`` (160 paired
12 s flights).
"""

import sys
import tempfile

import pyarrow.parquet as pq

from _common import dump, header
from cadc.campaign import load_campaign, run_campaign
from cadc.campaign.run import resolve_campaign_gains

if __name__ == "__main__":
    flights = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    name = sys.argv[2] if len(sys.argv) > 2 else "robustness-square"
    header(f"campaign: {name}, first {flights} flights")
    plan = load_campaign(name, flights=flights)
    resolve_campaign_gains(plan, [0])  # fills the synthesis cache for both runs
    res = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            o = run_campaign(plan, out, workers=workers)
            times = pq.read_table(f"{out}/timings.parquet").column("timing.row_s").to_pylist()
        total = float(sum(times))
        res[f"workers_{workers}"] = {
            "where": o.where,
            "wall_s": o.wall_s,
            "sum_flight_s": total,
            "mean_flight_s": total / flights,
            "wall_over_ideal": o.wall_s / (total / workers),
        }
    res["speedup_2_vs_1"] = res["workers_1"]["wall_s"] / res["workers_2"]["wall_s"]
    dump(res)
