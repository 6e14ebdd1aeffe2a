"""One MPC re-plan with every available QP backend (paper and default configuration)."""

import argparse

from _common import dump, header
from cadc.bench.suite import bench_backends
from cadc.scenario import load_scenario

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=300, help="passes over the re-plan sequence")
    args = ap.parse_args()
    header("MPC re-plan [us]")
    for name in ("paper-step20", "smooth-step20"):
        stats, notes = bench_backends(load_scenario(name), args.repeats)
        print(f"## {name}")
        dump({"replan_us": stats, "notes": notes})
