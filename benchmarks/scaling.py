"""Re-plan time against the number of control points per flat output (10, 20, 40)."""

from _common import dump, header
from cadc.bench.suite import bench_scaling

if __name__ == "__main__":
    header("scaling of the re-plan [us]")
    dump(bench_scaling((10, 20, 40), repeats=200))
