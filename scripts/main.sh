#!/usr/bin/env bash
# The main job on the embedded defaults: set everything up, then run the whole SAVE loop on the
# `main` config (configs/main.yaml; the tests use configs/smoke.yaml) — the inference service
# (embedded: HTTP + gRPC on loopback, SQLite in the run folder), local simulation workers that
# call it over gRPC as a robot would, and the acquisition controller (pretrain, select, collect,
# fine-tune, reload, evaluate; then the calibration and failure-detection experiments and their
# reports). It ends by printing the report path and the service's URL, and keeps serving the
# final ensemble (dashboard at <url>/dashboard) until Ctrl-C; UQVLA_DEMO_EXIT=1 stops after the
# report. A rerun with the same folder resumes (finished stages are skipped); UQVLA_RUN_DIR
# moves it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --no-browser  # the browser is only for the dashboard tests

RUN_DIR=${UQVLA_RUN_DIR:-runs/main}
KEEP=(--keep-serving)
if [ "${UQVLA_DEMO_EXIT:-0}" = 1 ]; then KEEP=(); fi
export MUJOCO_GL=${MUJOCO_GL:-egl} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl}
exec .venv/bin/uqvla run configs/main.yaml --out "$RUN_DIR" "${KEEP[@]}"
