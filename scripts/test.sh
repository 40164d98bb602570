#!/usr/bin/env bash
# Set up, lint, type-check the runtime packages, then the whole test suite. Pass pytest
# options through, e.g.
#   bash scripts/test.sh -m "not slow"     # the quick subset
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/mypy          # the packages of [tool.mypy] in pyproject.toml
# Two workers, CI's two cores (pytest-xdist; a free worker takes tests from a busy one's
# queue). One BLAS/OpenMP thread per worker: two workers' numpy and torch would otherwise run
# four threads on two cores. GAZECORR_TEST_WORKERS=0 runs the suite in this process.
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1} \
  MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
workers=${GAZECORR_TEST_WORKERS:-2}
if [ "$workers" = 0 ]; then
  exec .venv/bin/python -m pytest "$@"
fi
exec .venv/bin/python -m pytest -n "$workers" --dist worksteal "$@"
