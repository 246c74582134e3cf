# Sourced by scripts/demo.sh and scripts/test.sh: find Python 3.12, create .venv, install the package.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${FORGE_VENV:-$ROOT/.venv}"

find_python() {
  local candidates=()
  [ -n "${PYTHON:-}" ] && candidates+=("$PYTHON")
  candidates+=(python3.12)
  if command -v pyenv >/dev/null 2>&1; then
    candidates+=("$(pyenv root)"/versions/3.12*/bin/python3.12)
  fi
  candidates+=("$HOME"/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12 python3)
  for py in "${candidates[@]}"; do
    # a pyenv shim can exist and still fail, so ask the interpreter itself
    if "$py" -c 'import sys; sys.exit(0 if sys.version_info[:2] >= (3, 12) else 1)' >/dev/null 2>&1; then
      echo "$py"; return 0
    fi
  done
  return 1
}

if [ ! -x "$VENV/bin/python" ]; then
  PY="$(find_python)" || {
    echo "error: Python >= 3.12 not found (LeRobot 0.6 needs it); install it (e.g. 'pyenv install 3.12') or set PYTHON=/path/to/python3.12" >&2
    exit 1
  }
  echo "creating $VENV with $PY"
  "$PY" -m venv "$VENV" || { echo "error: '$PY -m venv' failed; install the venv module for that Python" >&2; exit 1; }
fi

# (re)install when pyproject.toml changed since the last install
STAMP="$VENV/.forge-installed"
HASH="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
  echo "installing lerobot_policy_forge and its dependencies into $VENV (first time: several minutes, ~6 GB)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -e "$ROOT[test]" || {
    echo "error: pip install failed (see above); PyPI must be reachable for the first install" >&2; exit 1; }
  echo "$HASH" > "$STAMP"
fi

export MUJOCO_GL="${MUJOCO_GL:-egl}"   # offscreen rendering (Mesa llvmpipe on a CPU machine)
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-$MUJOCO_GL}"
export HF_HUB_OFFLINE=1                 # nothing is downloaded at run time
PYTHON_BIN="$VENV/bin/python"
