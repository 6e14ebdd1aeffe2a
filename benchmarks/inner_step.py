"""One inner-loop step: compiled kernel and the Python reference blocks."""

from _common import dump, header
from cadc.bench.suite import bench_inner_step

if __name__ == "__main__":
    header("inner-loop step [us]")
    dump(bench_inner_step(blocks=1000))
