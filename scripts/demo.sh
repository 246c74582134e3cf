#!/usr/bin/env bash
# The main job of the README on the small embedded default; creates .venv if needed.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"
exec "$VENV/bin/forge-demo" "$@"
