#!/usr/bin/env bash
# The service demo on the embedded defaults: set everything up, start the inference service
# (HTTP :8000 + gRPC :50051 on loopback, the embedded default ensemble — built locally and
# cached on first use — and SQLite), then make client calls against it as a robot and an
# operator would. The service keeps serving (dashboard at /dashboard) until Ctrl-C;
# UQVLA_DEMO_EXIT=1 stops it after the client calls.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh

HTTP_PORT=${UQVLA_HTTP_PORT:-8000}
GRPC_PORT=${UQVLA_GRPC_PORT:-50051}
RUN_DIR=${UQVLA_RUN_DIR:-runs/serve_demo}
mkdir -p "$RUN_DIR"

.venv/bin/uqvla serve --http-port "$HTTP_PORT" --grpc-port "$GRPC_PORT" \
    --db "$RUN_DIR/uqvla.sqlite" --torch-threads 1 --plain-logs > "$RUN_DIR/server.log" 2>&1 &
SERVER=$!
trap 'kill "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true' EXIT
echo "main: service starting (pid $SERVER; log $RUN_DIR/server.log; the first start builds the default ensemble, about a minute)"

.venv/bin/python scripts/demo_client.py --grpc "grpc://127.0.0.1:$GRPC_PORT" \
    --http "http://127.0.0.1:$HTTP_PORT" --wait 600

echo "main: service at http://127.0.0.1:$HTTP_PORT (dashboard: /dashboard, metrics: /metrics) and grpc://127.0.0.1:$GRPC_PORT"
if [ "${UQVLA_DEMO_EXIT:-0}" = 1 ]; then exit 0; fi
echo "main: serving until Ctrl-C"
wait "$SERVER"
