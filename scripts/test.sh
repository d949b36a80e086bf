#!/usr/bin/env bash
# Set up everything, then run the checks CI runs: generated-code drift, ruff, the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# the test-only imports the tests' own subprocesses and workers repeat (scripts/warm_imports.sh)
bash scripts/warm_imports.sh ray,schemathesis,hypothesis,pytest \
    lerobot.policies.smolvla.modeling_smolvla,uqvla.policies.lerobot.member,uqvla_sim.envs.libero_backend
export MUJOCO_GL="${MUJOCO_GL:-egl}" PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
bash scripts/gen_proto.sh --check
.venv/bin/ruff check .
.venv/bin/ruff format --check . || { echo "ruff format: run '.venv/bin/ruff format .'" >&2; exit 1; }
# Two pytest workers, whole files each (module fixtures are built once): 24 min against 31.5 min
# in one process on the 2-core machine, where one process kept 1.1 cores busy (docs/benchmarks.md,
# "Test suite"). UQVLA_TEST_WORKERS=0 runs the suite in one process.
workers="${UQVLA_TEST_WORKERS:-2}"
if [ "$workers" = 0 ]; then parallel=(); else parallel=(-n "$workers" --dist loadfile); fi
.venv/bin/python -m pytest -q -ra --durations=40 "${parallel[@]}" "$@"
