#!/usr/bin/env bash
# Set up, lint, type-check the runtime packages, then the whole test suite. Pass pytest
# options through, e.g.
#   bash scripts/test.sh -m "not slow"     # the quick subset
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/mypy          # the packages of [tool.mypy] in pyproject.toml
exec .venv/bin/python -m pytest "$@"
