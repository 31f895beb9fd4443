#!/usr/bin/env bash
# Creates (or checks) the project venv that tog-sim's DART backend embeds: .venv with the
# pinned dartpy and coal from python/requirements-sim.txt. TOG_PYTHON_VENV overrides the
# location. It must be made by the same python3 that pyo3 builds against (the first
# python3 on PATH, or PYO3_PYTHON).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${TOG_PYTHON_VENV:-.venv}"
python="${PYO3_PYTHON:-python3}"
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import dartpy, coal; assert dartpy.__version__ == '6.20.0'" 2>/dev/null; then
  exit 0
fi
echo "setting up $venv (dartpy 6.20.0, coal 3.0.3) with $("$python" --version 2>&1)" >&2
"$python" -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-sim.txt
"$venv/bin/python" -c "import dartpy, coal; print('dartpy', dartpy.__version__, '/ coal', coal.__version__)" >&2
