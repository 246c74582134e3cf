#!/usr/bin/env bash
# The test command of the README (and of CI): creates .venv if needed, then runs the whole suite.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"
exec "$PYTHON_BIN" -m pytest -q "$@"
