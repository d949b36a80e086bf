#!/usr/bin/env bash
# Regenerate the committed gRPC/protobuf stubs. -I proto makes the file path under proto/ the
# Python package path, so generated imports are right without rewriting.
# --check: regenerate into a temp copy and fail if the committed files differ.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=clients
if [ "${1:-}" = "--check" ]; then
    OUT=$(mktemp -d); trap 'rm -rf "$OUT"' EXIT
fi
"$PY" -m grpc_tools.protoc -I proto --python_out="$OUT" --pyi_out="$OUT" --grpc_python_out="$OUT" \
    proto/uqvla_client/v1/uncertainty.proto
if [ "${1:-}" = "--check" ]; then
    for f in uncertainty_pb2.py uncertainty_pb2.pyi uncertainty_pb2_grpc.py; do
        diff -q "$OUT/uqvla_client/v1/$f" "clients/uqvla_client/v1/$f" >/dev/null \
            || { echo "generated stubs are stale: run scripts/gen_proto.sh ($f)" >&2; exit 1; }
    done
    echo "proto stubs up to date"
fi
