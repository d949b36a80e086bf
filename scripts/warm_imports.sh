#!/usr/bin/env bash
# Byte-compile what the jobs import, once: `warm_imports.sh GROUP...`, each GROUP a
# comma-separated list of modules imported by one process, the groups side by side.
# Neither installer compiles (pip --no-compile, uv by default: all ~23k modules of .venv take
# minutes), and an environment may set PYTHONDONTWRITEBYTECODE (this project's machines do), in
# which case no process ever writes a .pyc and every process of every job compiles the same
# modules again. Measured on the main job: a fresh clone's D_pre took 2 min 8 s against 1 min
# 14 s in a checkout with compiled modules (each sim worker compiled LeRobot's dataset stack,
# ~11 s of CPU, at its start). Unsetting the variable here writes the .pyc files of exactly
# these imports (into .venv, and the repository's git-ignored __pycache__ folders).
set -uo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-egl} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl}
for group in "$@"; do
    env -u PYTHONDONTWRITEBYTECODE .venv/bin/python -c "import ${group}" >/dev/null 2>&1 &
done
wait
