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
# A group that fails to import (a module renamed, say) only loses its warm-up, so setup goes
# on, but it says which group, since the jobs would then compile those modules again.
pids=()
for group in "$@"; do
    env -u PYTHONDONTWRITEBYTECODE .venv/bin/python -c "import ${group}" >/dev/null 2>&1 &
    pids+=($!)
done
for i in "${!pids[@]}"; do
    wait "${pids[$i]}" || echo "warm_imports: importing ${@:$((i + 1)):1} failed; not compiled" >&2
done
