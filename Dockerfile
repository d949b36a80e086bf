# syntax=docker/dockerfile:1
# Two images from one file:
#   docker build --target server     -t uqvla-server .
#   docker build --target sim-worker -t uqvla-sim .
# The server binds 0.0.0.0 inside the container, so it needs UQVLA_TOKEN (it refuses an open
# bind without one):
#   docker run --gpus all -p 8000:8000 -p 50051:50051 -e UQVLA_TOKEN=... \
#       -v $PWD/ensemble:/models/ensemble -v uqvla-data:/data uqvla-server
# CPU-only torch (smaller image): --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

ARG PYTHON_VERSION=3.12

FROM python:${PYTHON_VERSION}-slim AS base
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN useradd --create-home --uid 1000 uqvla
WORKDIR /opt/uqvla
# Only what the packages need: no .venv, runs or caches from the build context.
COPY clients/ clients/
COPY proto/ proto/
# the client SDK alone (numpy, httpx, grpcio): what robots and sim images talk through
RUN pip install ./clients

FROM base AS project
ARG TORCH_INDEX_URL=""
COPY pyproject.toml README.md ./
COPY service/ service/
COPY sim_worker/ sim_worker/
RUN if [ -n "$TORCH_INDEX_URL" ]; then pip install torch --index-url "$TORCH_INDEX_URL"; fi

# ---- inference service: HTTP :8000, gRPC :50051 -----------------------------------------
FROM project AS server
RUN pip install .
RUN mkdir -p /data /models && chown uqvla /data
USER uqvla
ENV UQVLA_HOST=0.0.0.0 UQVLA_HTTP_PORT=8000 UQVLA_GRPC_PORT=50051 \
    UQVLA_ENSEMBLE_DIR=/models/ensemble UQVLA_DB_PATH=/data/uqvla.sqlite
EXPOSE 8000 50051
HEALTHCHECK --interval=15s --timeout=3s --start-period=60s \
    CMD python -c "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/readyz', timeout=2)"
ENTRYPOINT ["uqvla", "serve"]

# ---- simulation worker: robosuite / LIBERO episodes against a remote service -------------
FROM project AS sim-worker
# EGL / GL libraries for offscreen MuJoCo rendering
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libgles2 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
RUN pip install ".[sim]"
USER uqvla
ENV MUJOCO_GL=egl PYOPENGL_PLATFORM=egl
ENTRYPOINT ["uqvla-sim"]
