#!/bin/sh
# Branch coverage of src/cadc (cadc/bench omitted, see [tool.coverage] in pyproject.toml).
#
# coverage.py cannot trace numba-compiled code, so a second pass runs the tests that drive the
# compiled code (the simulator's inner loop, the fused re-plan, the plan evaluation, and the
# twins of the drag, motor, sensor and wind models) with NUMBA_DISABLE_JIT=1: the same functions
# then run as plain Python and are measured. The wind file's statistical tests are left out of
# that pass (millions of steps in Python); its twin tests are in.
# Usage: sh tools/coverage.sh [extra pytest arguments for the first pass]
# Writes .coverage and coverage.json; prints the per-file table with the missing lines.
set -e
export MPLBACKEND=Agg
rm -f .coverage
python -m pytest -q -p no:cacheprovider --cov=cadc --cov-report= --durations=25 "$@"
NUMBA_DISABLE_JIT=1 python -m pytest -q -p no:cacheprovider -m "not slow" --cov=cadc \
    --cov-append --cov-report= \
    tests/test_engines.py tests/test_failure_paths.py tests/test_mpc.py tests/test_bspline.py \
    tests/test_plant_blocks.py
NUMBA_DISABLE_JIT=1 python -m pytest -q -p no:cacheprovider -m "not slow" --cov=cadc \
    --cov-append --cov-report= tests/test_wind.py -k "twin or shapes"
python -m coverage report --show-missing
python -m coverage json -q -o coverage.json
