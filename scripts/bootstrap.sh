#!/usr/bin/env bash
# Idempotent set-up of everything the project needs on a fresh Debian machine:
# system packages (chromium for the wizard's browser tests), a virtualenv in .venv,
# the CPU build of torch first (an unpinned torch would pull a multi-GB CUDA build),
# then the project with its training and test extras. Re-runs are cheap: a stamp of the
# inputs' hash skips the pip step when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VENV=${VENV:-.venv}

# System packages: chromium for the wizard's browser tests, python3-venv where Debian's
# python3 lacks ensurepip (a plain `python3 -m venv` fails there).
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
"$PY" -c "import ensurepip" 2>/dev/null || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ] && [ "${GAZECORR_SKIP_APT:-0}" != 1 ]; then
  if command -v apt-get >/dev/null 2>&1; then
    echo "[bootstrap] installing Debian packages: ${need[*]}"
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "[bootstrap] warning: no apt-get; missing ${need[*]} (browser tests will be skipped)" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[bootstrap] creating $VENV"
  "$PY" -m venv "$VENV"
fi
stamp="$VENV/.gazecorr-stamp"
want=$(cat pyproject.toml scripts/bootstrap.sh | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  "$VENV/bin/python" -m pip install -q --upgrade pip
  if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "[bootstrap] installing torch 2.13.0 (CPU build)"
    "$VENV/bin/python" -m pip install -q torch==2.13.0
  fi
  echo "[bootstrap] installing pupil-gazecorr with training and test extras"
  "$VENV/bin/python" -m pip install -q -e ".[training,test]"
  # real-time-screen-gaze (for the tested example of its GazeMapper fed corrected gaze)
  # requires OpenCV's GUI build, which would shadow the headless one: install it and its two
  # pure dependencies without theirs; cv2 is already here (contrib, headless).
  "$VENV/bin/python" -m pip install -q --no-deps "real-time-screen-gaze>=1.1,<2" \
    "surface-tracker>=0.0.1" "pupil-apriltags>=1.0.4"
  echo "$want" > "$stamp"
fi
# Byte-compile the checkout, as `pip install .` does for an installed package: an editable
# install does not, and where PYTHONDONTWRITEBYTECODE is set (this project's machines) every
# import of the drop-in would compile its modules again, ~0.05 s that the original's
# installed modules never pay (the swapped examples' start-up is compared with theirs).
"$VENV/bin/python" -m compileall -q pupil_gazecorr calibration_wizard training >/dev/null
