#!/usr/bin/env bash
# Set up uqvla on a fresh machine: a Python 3.12 virtualenv in .venv with the service,
# the client SDK, the simulation workers and the dev tools installed (editable).
# --no-browser: skip Chromium and Playwright (only the dashboard's browser tests use them;
# scripts/main.sh passes it).
set -euo pipefail
cd "$(dirname "$0")/.."
BROWSER=1
for arg in "$@"; do
    case "$arg" in
        --no-browser) BROWSER=0 ;;
        *) echo "setup: unknown option $arg (known: --no-browser)" >&2; exit 2 ;;
    esac
done

find_python312() {
    for cand in "${UQVLA_PYTHON:-}" python3.12 "$HOME/.pyenv/versions"/3.12*/bin/python3.12 \
                /root/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12; do
        [ -n "$cand" ] || continue
        if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
            command -v "$cand"; return 0
        fi
    done
    if command -v pyenv >/dev/null 2>&1; then
        local v; v=$(pyenv versions --bare | grep -E '^3\.12(\.|$)' | tail -1 || true)
        if [ -n "$v" ]; then echo "$(pyenv root)/versions/$v/bin/python3.12"; return 0; fi
    fi
    return 1
}

PY=$(find_python312) || { echo "setup: no Python 3.12 interpreter found (install one, or set UQVLA_PYTHON)" >&2; exit 1; }
echo "setup: using $PY"

# EGL (Mesa) for MuJoCo offscreen rendering on the CPU; only when missing and we are root.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1 libgles2 libegl-mesa0 >/dev/null
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
# The installer is uv (bootstrapped into .venv with pip): it downloads and unpacks wheels in
# parallel and hard-links them from its cache (~/.cache/uv), so a second clone installs the
# ~8 GB environment in about a minute instead of pip's ~3.5 min (103 s with its cache empty;
# README.md, "What they cost").
# uv does not read pip's config, so a configured pip index is handed over. Where uv cannot be
# installed, pip does the same install (--no-compile: Python compiles what it imports on first
# use instead of pip compiling all ~8 GB, one file after another).
PACKAGES=(-e ./clients -e ./sim_worker -e '.[sim,dev]')
if .venv/bin/python -m pip install -q 'uv>=0.13,<0.14' >/dev/null 2>&1; then  # 0.13.15 measured
    index=$(.venv/bin/python -m pip config get global.index-url 2>/dev/null || true)
    if [ -n "$index" ]; then export UV_DEFAULT_INDEX="$index"; fi
    .venv/bin/uv pip install -q --python .venv/bin/python "${PACKAGES[@]}"
else
    echo "setup: uv could not be installed; installing with pip (slower)" >&2
    .venv/bin/python -m pip install -q --upgrade pip >/dev/null
    .venv/bin/python -m pip install -q --no-compile "${PACKAGES[@]}"
fi
# one cv2 distribution (the headless build): robosuite/hf-libero and lerobot each pull their own
bash scripts/keep_headless_opencv.sh .venv/bin/python
# Compiled modules for what the jobs import (scripts/warm_imports.sh says why): the sim
# workers' LeRobot dataset stack, and the controller, service, workers and reports.
bash scripts/warm_imports.sh lerobot.datasets.lerobot_dataset \
    uqvla.cli,uqvla.controller.rounds,uqvla.controller.reports,uqvla.controller.member_training,uqvla.server.launch,uqvla_sim.jobs,uqvla_sim.envs.tabletop,robosuite,matplotlib.pyplot
# Chromium (Debian's package) for the dashboard's browser tests; never a downloaded browser build.
if [ "$BROWSER" = 1 ]; then bash scripts/install_browser.sh >/dev/null; fi
echo "setup: done (.venv)"
