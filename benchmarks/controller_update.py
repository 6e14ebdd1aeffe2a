"""Cost of one cadc.Controller.update (docs/guide/embedding.md) on paper-square: compiled and
Python paths."""

from _common import dump, header
from cadc.bench.suite import bench_controller_update

if __name__ == "__main__":
    header("Controller.update")
    dump(bench_controller_update(steps=20000))
