#!/bin/sh
# Branch coverage of src/cadc (cadc/bench omitted, see [tool.coverage] in pyproject.toml).
#
# coverage.py cannot trace numba-compiled code, so a second pass runs the tests that drive the
# compiled kernels (the simulator's inner loop, the fused re-plan, the plan evaluation) with
# NUMBA_DISABLE_JIT=1: the same functions then run as plain Python and are measured.
# Usage: sh tools/coverage.sh [extra pytest arguments for the first pass]
set -e
export MPLBACKEND=Agg
rm -f .coverage
python -m pytest -q -p no:cacheprovider --cov=cadc --cov-report= --durations=25 "$@"
NUMBA_DISABLE_JIT=1 python -m pytest -q -p no:cacheprovider -m "not slow" --cov=cadc \
    --cov-append --cov-report=term-missing \
    tests/test_engines.py tests/test_failure_paths.py tests/test_mpc.py tests/test_bspline.py
