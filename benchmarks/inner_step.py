"""One inner-loop step: compiled kernel and the Python reference blocks.

Usage: python benchmarks/inner_step.py [chadc | hinf-integral | se3]
"""

import sys

from _common import dump, header
from cadc.bench.suite import bench_inner_step

if __name__ == "__main__":
    controller = sys.argv[1] if len(sys.argv) > 1 else "chadc"
    header(f"inner-loop step [us], {controller}")
    dump(bench_inner_step(blocks=1000, controller=controller))
