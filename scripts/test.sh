#!/usr/bin/env bash
# The test command of the README (and of CI): creates .venv if needed, lints, then runs the whole suite.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"
"$VENV/bin/ruff" check .   # LeRobot's lint rules ([tool.ruff] in pyproject.toml)
exec "$PYTHON_BIN" -m pytest -q "$@"
