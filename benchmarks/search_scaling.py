"""The design search with 1 and with 2 (or N) workers: wall time, the speed-up, equal designs.

Usage: python benchmarks/search_scaling.py [--family chadc] [--trials 16] [--batch 8]
       [--flights 2] [--workers 2] [--campaign training]

Runs the same search (in memory, the same seed) once in this process (``workers = 1``) and once
on a local Dask cluster of ``--workers`` processes, after one untimed warm-up trial per setting
so that neither pays the compiled kernels' first load; checks that both found the same designs
with the same scores and prints the ratio of their wall times. The search's own set-up (the
cluster's start) is timed separately.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from _common import dump, header
from cadc.tune import load_set, tune
from cadc.tune.flights import controller_model, prepare_task
from cadc.tune.pool import Pool, open_pool
from cadc.tune.space import default_designs


def _search(args: argparse.Namespace, pool: Pool, trials: int) -> tuple[float, list[dict]]:
    plans = load_set(args.campaign)
    t0 = time.perf_counter()
    got = tune(
        args.family, plans, flights=args.flights, trials=trials, batch=args.batch,
        max_gain=154.0, seed=args.seed, pool=pool,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    keys = ("trial", "state", "design", "gain_budget", "noise_budget_rad_s", "flown")
    # a failed synthesis's message may differ in its digits between processes (SCS's inaccurate
    # answers); designs, budgets and scores may not. JSON compares NaN with NaN.
    rows = [{k: r[k] for k in keys} | {"score": r["median_tracking_rmse_m"]} for r in
            sorted((t.record() for t in got), key=lambda r: r["trial"])]  # fmt: skip
    return wall, json.loads(json.dumps(rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="chadc")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--flights", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--campaign", nargs="+", default=["training"])
    args = ap.parse_args()
    header(f"design search, 1 against {args.workers} workers")
    out: dict[str, object] = {"settings": vars(args), "load_average": os.getloadavg()}
    records = {}
    for w in (1, args.workers):
        t0 = time.perf_counter()
        pool = open_pool(w, None)
        start_s = time.perf_counter() - t0
        try:
            _warm(args, pool, w)
            wall, records[w] = _search(args, pool, args.trials)
        finally:
            pool.close()
        out[f"workers_{w}"] = {"pool_start_s": start_s, "search_s": wall, "where": pool.where}
        print(f"{w} worker(s): {wall:.1f} s ({pool.where}; started in {start_s:.1f} s)")
    same = json.dumps(records[1]) == json.dumps(records[args.workers])
    times = {w: out[f"workers_{w}"]["search_s"] for w in (1, args.workers)}  # type: ignore[index]
    ratio = times[1] / times[args.workers]
    out |= {"speedup": ratio, "same_designs_and_scores": same}
    out["load_average_after"] = os.getloadavg()
    print(f"speed-up {ratio:.2f}x with {args.workers} workers; same designs and scores: {same}")
    dump(out)


def _warm(args: argparse.Namespace, pool: Pool, workers: int) -> None:
    """Every worker loads the kernels and the solvers: a design's budgets, twice per worker."""
    params = controller_model(load_set(args.campaign))
    d = default_designs(args.family)[0]
    for _ in range(2 * workers):
        pool.submit(prepare_task, args.family, d, params, 154.0, None)
    for _ in range(2 * workers):
        pool.next()


if __name__ == "__main__":
    main()
