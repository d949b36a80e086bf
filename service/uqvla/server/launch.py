"""Run the HTTP and gRPC servers on one event loop.

``serve_in_thread(settings)`` (docs/architecture.md "Transport and errors") runs them in a background thread, ports 0 =
ephemeral, and returns a handle with ``http_url``, ``grpc_address`` and ``stop()``; tests and
the bench use it. ``serve_forever(settings)`` is the blocking entry behind ``uqvla serve``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import sqlite3
import threading
from dataclasses import dataclass, field
from typing import Any

import uvicorn
from grpc_health.v1 import health_pb2

from uqvla.server.engine import Engine, ScoreFn
from uqvla.server.events import EventBus
from uqvla.server.grpc_server import SERVICE_NAME, build_server
from uqvla.server.http_app import create_app
from uqvla.server.http_transport import BoundedH11Protocol
from uqvla.server.metrics import ServiceMetrics
from uqvla.server.models import EnsembleLoader, ModelManager, default_loader
from uqvla.server.scoring import score_batch
from uqvla.server.services import Services
from uqvla.server.settings import ServerSettings
from uqvla.server.store import Store
from uqvla_client.exit_codes import ExitCode

log = logging.getLogger("uqvla.server")


class StartupError(Exception):
    """The server could not start; the message is one line naming the cause (``uqvla serve``
    prints it and exits with ``exit_code`` instead of a traceback; docs/cli.md)."""

    def __init__(self, message: str, exit_code: ExitCode = ExitCode.CANNOT_START) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def _reason(exc: BaseException) -> str:
    text = getattr(exc, "message", None) or getattr(exc, "strerror", None) or str(exc)
    return " ".join(str(text).split()) or type(exc).__name__


def build_services(
    settings: ServerSettings,
    *,
    ensemble: Any | None = None,
    loader: EnsembleLoader = default_loader,
    score_fn: ScoreFn = score_batch,
) -> Services:
    """Wire models -> engine -> store -> services; loads the ensemble (errors raise here)."""
    if settings.torch_threads is not None:
        import torch

        torch.set_num_threads(settings.torch_threads)
    models = ModelManager(
        loader=loader, default_path=settings.ensemble_dir, ensemble_roots=settings.ensemble_roots
    )
    if ensemble is not None:
        models.install(ensemble)
    elif settings.ensemble_dir is not None:
        try:
            models.load_sync()
        except Exception as exc:
            raise StartupError(
                f"cannot load the ensemble {str(settings.ensemble_dir)!r}: {_reason(exc)}",
                ExitCode.NO_ENSEMBLE,
            ) from exc
    metrics = ServiceMetrics(access_log_sample=settings.access_log_sample)
    if models.current is not None:
        metrics.version.info({"version": models.current.version})
    engine = Engine(
        models,
        max_batch=settings.max_batch,
        max_wait_ms=settings.max_wait_ms,
        max_queue=settings.max_queue,
        retry_after_s=settings.retry_after_s,
        score_fn=score_fn,
        observer=metrics,
        torch_threads=settings.torch_threads,
    )
    try:
        store = Store(settings.db_path)
    except (OSError, sqlite3.Error) as exc:
        raise StartupError(
            f"cannot open the database {str(settings.db_path)!r}: {_reason(exc)}"
        ) from exc
    return Services(settings, models, engine, store, EventBus(), metrics)


def _bind(host: str, port: int, what: str = "HTTP") -> socket.socket:
    try:
        return _bind_socket(host, port)
    except OSError as exc:
        raise StartupError(
            f"cannot bind {what} to {host}:{port}: {_reason(exc)}", ExitCode.PORT_IN_USE
        ) from exc


def _bind_socket(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # proto=IPPROTO_TCP matters: asyncio only sets TCP_NODELAY on accepted sockets whose proto
    # says TCP, and without it Nagle + delayed ACKs add ~40 ms to every HTTP response
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(2048)
    sock.setblocking(False)
    return sock


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


@dataclass
class ServerHandle:
    services: Services
    http_url: str = ""
    grpc_address: str = ""
    _loop: asyncio.AbstractEventLoop | None = None
    _stop: asyncio.Event | None = None
    _thread: threading.Thread | None = None
    _ready: threading.Event = field(default_factory=threading.Event)
    _error: BaseException | None = None

    def stop(self, timeout: float = 30.0) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop already finished
                self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout)

    def __enter__(self) -> ServerHandle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


async def run_servers(settings: ServerSettings, handle: ServerHandle) -> None:
    """Start engine, HTTP and gRPC; serve until ``handle._stop`` is set; shut down in order."""
    s = handle.services
    handle._loop = asyncio.get_running_loop()
    handle._stop = asyncio.Event()
    await s.engine.start()
    http_server = http_task = grpc_server = health = None
    try:
        if settings.enable_grpc and settings.grpc_port:
            # probe before anything starts: grpc's own bind failure is a C-core log line, and a
            # started HTTP server would log its start and stop around the one-line cause
            _bind(settings.host, settings.grpc_port, "gRPC").close()
        if settings.enable_http:
            sock = _bind(settings.host, settings.http_port)
            port = sock.getsockname()[1]
            config = uvicorn.Config(
                create_app(s, settings),
                log_config=None,
                access_log=False,
                lifespan="off",
                ws="none",
                http=BoundedH11Protocol.with_timeouts(
                    settings.http_header_timeout_s, settings.http_body_timeout_s
                ),
                timeout_graceful_shutdown=5,
            )
            http_server = uvicorn.Server(config)
            http_task = asyncio.create_task(http_server.serve(sockets=[sock]))
            while not http_server.started:
                if http_task.done():
                    http_task.result()  # re-raise a startup failure
                await asyncio.sleep(0.01)
            handle.http_url = f"http://{_url_host(settings.host)}:{port}"
        if settings.enable_grpc:
            grpc_server, health = build_server(s, settings)
            address = f"{_url_host(settings.host)}:{settings.grpc_port}"
            try:
                port = grpc_server.add_insecure_port(address)
            except RuntimeError as exc:
                raise StartupError(
                    f"cannot bind gRPC to {address}: {_reason(exc)}", ExitCode.PORT_IN_USE
                ) from exc
            if port == 0:
                raise StartupError(f"cannot bind gRPC to {address}", ExitCode.PORT_IN_USE)
            await grpc_server.start()
            for name in ("", SERVICE_NAME):
                await health.set(name, health_pb2.HealthCheckResponse.SERVING)
            handle.grpc_address = f"{_url_host(settings.host)}:{port}"
        log.info(
            "uqvla serving",
            extra={
                "http": handle.http_url,
                "grpc": handle.grpc_address,
                "ensemble_version": s.models.current.version if s.models.current else None,
            },
        )
        handle._ready.set()
        await handle._stop.wait()
    except Exception as exc:
        if handle._ready.is_set() or isinstance(exc, StartupError):
            raise
        raise StartupError(f"startup failed: {_reason(exc)}") from exc
    finally:
        if handle._ready.is_set():
            log.info("uqvla shutting down")
        if health is not None:
            await health.enter_graceful_shutdown()
        s.bus.close()
        if grpc_server is not None:
            await grpc_server.stop(grace=5)
        if http_server is not None and http_task is not None:
            http_server.should_exit = True
            with contextlib.suppress(asyncio.CancelledError):
                await http_task
        await s.engine.stop()
        s.store.close()


def serve_in_thread(
    settings: ServerSettings,
    *,
    ensemble: Any | None = None,
    loader: EnsembleLoader = default_loader,
    score_fn: ScoreFn = score_batch,
    startup_timeout: float = 30.0,
) -> ServerHandle:
    """Both servers in a daemon thread; returns once they accept connections."""
    handle = ServerHandle(
        services=build_services(settings, ensemble=ensemble, loader=loader, score_fn=score_fn)
    )

    def main() -> None:
        try:
            asyncio.run(run_servers(settings, handle))
        except BaseException as exc:  # surfaced to the caller below
            handle._error = exc
            handle._ready.set()

    handle._thread = threading.Thread(target=main, name="uqvla-server", daemon=True)
    handle._thread.start()
    if not handle._ready.wait(startup_timeout):
        handle.stop()
        raise TimeoutError(f"servers did not start within {startup_timeout} s")
    if handle._error is not None:
        raise RuntimeError(f"server failed to start: {handle._error}") from handle._error
    return handle


def serve_forever(settings: ServerSettings) -> None:
    """Blocking entry for ``uqvla serve``: runs until SIGINT / SIGTERM."""
    handle = ServerHandle(services=build_services(settings))

    async def main() -> None:
        task = asyncio.create_task(run_servers(settings, handle))
        loop = asyncio.get_running_loop()
        while handle._stop is None:
            if task.done():
                return task.result()
            await asyncio.sleep(0.01)
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, handle._stop.set)
        await task

    asyncio.run(main())
