#!/usr/bin/env bash
# Creates (or checks) the venv of the open-source IK baselines (python/ik_baselines.py: pink
# on pinocchio, and ikpy) that TOG's IK benchmark compares with its own QP IK: the pinned
# python/requirements-ik.txt, all wheels, from PyPI. TOG_IK_VENV overrides the location
# (default <repo>/.venv-ik); TOG_IK_PYTHON the interpreter (default python3; the pins are
# for CPython 3.11, numpy 2.4 needs >= 3.11). Idempotent: a stamp file in the venv holds
# the hash of the requirements and the interpreter version, and a matching stamp plus a
# working import skips everything. About 200 MB of downloads, ~700 MB installed.
set -euo pipefail
cd "$(dirname "$0")/.."
req=python/requirements-ik.txt
venv="${TOG_IK_VENV:-$PWD/.venv-ik}"
python="${TOG_IK_PYTHON:-python3}"
stamp="$venv/.tog-requirements-ik.sha256"

if ! command -v "$python" >/dev/null 2>&1; then
  echo "setup-ik-baselines.sh: $python not found; set TOG_IK_PYTHON" >&2
  exit 2
fi
want="$( (sha256sum "$req" | cut -d' ' -f1; "$python" -c 'import sys; print(sys.version.split()[0])') | sha256sum | cut -d' ' -f1)"

check() {
  [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] || return 1
  "$venv/bin/python" -c 'import pinocchio, pink, ikpy, qpsolvers, daqp' 2>/dev/null
}

if check; then
  exit 0
fi
# One setup at a time: a second run racing a half-made venv (no pyvenv.cfg yet) would run
# the base interpreter's pip and install into the global site-packages.
if command -v flock >/dev/null 2>&1; then
  exec 9>"${TMPDIR:-/tmp}/setup-ik-baselines-$(printf %s "$venv" | cksum | cut -d' ' -f1).lock"
  flock 9
  if check; then
    exit 0
  fi
fi
if ! "$python" -c 'import sys; assert sys.version_info[:2] >= (3, 11)' 2>/dev/null; then
  echo "setup-ik-baselines.sh: $python is $("$python" --version 2>&1 || true), the pins need 3.11; set TOG_IK_PYTHON" >&2
  exit 2
fi
echo "setting up $venv (pin-pink, pin, ikpy, daqp from $req) with $("$python" --version 2>&1)" >&2
if [ ! -x "$venv/bin/python" ] || [ ! -f "$venv/pyvenv.cfg" ]; then
  rm -rf "$venv"
  "$python" -m venv "$venv"
fi
if ! "$venv/bin/python" -c 'import sys; assert sys.prefix != sys.base_prefix'; then
  echo "setup-ik-baselines.sh: $venv/bin/python is not a venv interpreter; refusing to pip install" >&2
  exit 1
fi
rm -f "$stamp"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --only-binary=:all: -r "$req"
"$venv/bin/python" -c 'import pinocchio, pink, ikpy, qpsolvers
print("pin", pinocchio.__version__, "/ pink", pink.__version__, "/ ikpy", ikpy.__version__,
      "/ QP backends", ", ".join(qpsolvers.available_solvers))' >&2
echo "$want" >"$stamp"
