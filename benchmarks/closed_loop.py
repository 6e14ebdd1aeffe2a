"""Real-time factor of the whole paper-square closed loop (45 s of flight at 1 kHz)."""

from _common import dump, header
from cadc.bench.suite import bench_closed_loop

if __name__ == "__main__":
    header("closed loop")
    dump(bench_closed_loop("paper-square", repeats=5))
