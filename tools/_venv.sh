# Sourced by tools/test and tools/demo: create or refresh the project's virtual environment.
VENV="${CDPS_VENV:-$ROOT/.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
PY="$VENV/bin/python"
STAMP="$VENV/.cdps-installed"
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ]; then
  "$PY" -m pip install -q --upgrade pip >/dev/null
  "$PY" -m pip install -q -e "$ROOT[test,hil]"
  touch "$STAMP"
fi
export PATH="$VENV/bin:$PATH"
