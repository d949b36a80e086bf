#!/usr/bin/env bash
# One OpenCV in an environment: robosuite 1.4.0 and hf-libero 0.1.4 require opencv-python (the GUI
# build), lerobot requires opencv-python-headless; both unpack into the same cv2/ folder, so the
# later install overwrites part of the other (two builds mixed in one folder). Keep only the
# headless build (same cv2 API, no GUI windows, no Qt/X libraries). Uninstalling opencv-python
# deletes the shared files, hence the headless reinstall. `pip check` will then name the unmet
# "opencv-python" requirements of robosuite / hf-libero; nothing here uses cv2's GUI.
# Usage: keep_headless_opencv.sh PYTHON   (used by scripts/setup.sh and the Dockerfile)
set -euo pipefail
PY=${1:?usage: keep_headless_opencv.sh PYTHON}
version_of() { "$PY" -c "import importlib.metadata as m, sys; print(m.version(sys.argv[1]))" "$1" 2>/dev/null; }
if gui=$(version_of opencv-python); then
    # keep the headless version lerobot chose; with no headless build yet, the same release
    headless=$(version_of opencv-python-headless || echo "$gui")
    uv="$(dirname "$PY")/uv"  # setup.sh's installer, when it is there (its cache has the wheel)
    if [ -x "$uv" ]; then
        "$uv" pip uninstall -q --python "$PY" opencv-python
        "$uv" pip install -q --python "$PY" --no-deps --reinstall "opencv-python-headless==$headless"
    else
        "$PY" -m pip uninstall -q -y opencv-python
        "$PY" -m pip install -q --no-deps --force-reinstall "opencv-python-headless==$headless"
    fi
fi
"$PY" "$(dirname "$0")/check_one_opencv.py"
