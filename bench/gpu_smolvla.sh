#!/usr/bin/env bash
# act + VFD latency vs plain single-member sampling for two SmolVLA members with the real
# SmolVLM2-500M architecture sizes (random weights built from a local config; nothing is
# downloaded), at batch 1 and 32. Budget: <= 5 minutes on one CUDA GPU (building the two
# 0.45 B-parameter members directly on the GPU takes seconds; each timed point is 1 warm-up
# + 3 repeats).
#
#   bench/gpu_smolvla.sh                      # CUDA, real sizes, batches 1,32
#   bench/gpu_smolvla.sh --tiny --device cpu  # smoke test anywhere (tiny model)
#   bench/gpu_smolvla.sh --batches 1,8,32 --repeats 5
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
[ -x "$PY" ] || PY=python
export HF_HUB_OFFLINE=1 TOKENIZERS_PARALLELISM=false
preset=smolvlm2-500m
device=cuda
threads=0  # 0: leave torch's default intra-op threads (GPU runs)
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --tiny) preset=tiny; shift ;;
    --device) device="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    *) extra+=("$1"); shift ;;
  esac
done
if [ "$device" != "cpu" ]; then
  "$PY" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA GPU visible: use --device cpu (with --tiny) for a smoke test')"
  "$PY" -c "import torch; print('GPU:', torch.cuda.get_device_name(0))"
fi
exec timeout 300 "$PY" bench/smolvla.py latency --preset "$preset" --device "$device" \
  --threads "$threads" --batches 1,32 "${extra[@]}"
