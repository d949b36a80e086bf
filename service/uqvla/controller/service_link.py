"""The controller's connection to the inference service: an embedded one or a running one.

"embedded" starts ``serve_in_thread`` in this process (loopback, ephemeral ports, SQLite in
the experiment folder) once the first ensemble exists; workers reach it over gRPC exactly as
they would reach a remote one. With a remote address, ensemble folders must be visible to the
service at the same path (shared disk), because ``reload`` sends a path.
"""

from __future__ import annotations

import logging
from pathlib import Path

from uqvla.controller.config import ServiceConfig

log = logging.getLogger("uqvla.controller")

CALL_TIMEOUT_S = 600.0  # pool scoring of a large pool is one long call


def _loader(device: str):
    """Ensemble folders loaded onto ``device`` (cpu where no GPU is visible)."""
    import functools

    import torch

    from uqvla.ensemble import load_ensemble

    if device != "cpu" and not torch.cuda.is_available():
        log.warning("service.device %s: no GPU visible, serving on the cpu", device)
        device = "cpu"
    return functools.partial(load_ensemble, device=device)


class ServiceLink:
    def __init__(
        self, config: ServiceConfig, db_path: Path, dashboard_runs_dir: Path | None = None
    ) -> None:
        self.config = config
        self.db_path = db_path
        self.dashboard_runs_dir = dashboard_runs_dir
        self._handle = None
        self._client = None
        self.address = "" if config.address == "embedded" else config.address

    @property
    def embedded(self) -> bool:
        return self.config.address == "embedded"

    def start(self, ensemble_dir: Path) -> None:
        """Connect (embedded: start the service on ``ensemble_dir``); idempotent."""
        if self._client is not None:
            return
        if self.embedded:
            from uqvla.server.launch import serve_in_thread
            from uqvla.server.settings import DashboardSettings, ServerSettings

            # the dashboard's round history; without a folder of our own, the environment's
            dashboard = (
                DashboardSettings(runs_dir=self.dashboard_runs_dir)
                if self.dashboard_runs_dir is not None
                else DashboardSettings()
            )

            settings = ServerSettings(
                ensemble_dir=ensemble_dir,
                http_port=0,
                grpc_port=0,
                db_path=self.db_path,
                num_samples=self.config.num_samples,
                num_steps=self.config.num_steps,
                max_batch=self.config.max_batch,
                torch_threads=self.config.torch_threads,
                request_timeout_s=CALL_TIMEOUT_S,
                log_json=False,
                # reload sends the round's ensemble path: every ensemble lives in the run folder
                ensemble_roots=(self.db_path.parent,),
                dashboard=dashboard,
            )
            self._handle = serve_in_thread(settings, loader=_loader(self.config.device))
            self.address = f"grpc://{self._handle.grpc_address}"
            log.info("embedded service at %s (%s)", self._handle.http_url, self.address)
        from uqvla_client import connect

        self._client = connect(self.address, token=self.config.token, timeout=CALL_TIMEOUT_S)

    @property
    def http_url(self) -> str:
        if self._handle is not None:
            return self._handle.http_url
        return self.address

    @property
    def client(self):
        if self._client is None:
            raise RuntimeError("service: not started (no ensemble trained yet)")
        return self._client

    def serve(self, ensemble_dir: Path, version: str, *, force: bool = False) -> None:
        """Make the service serve ``version`` (reload only when it serves something else, or
        with ``force``: the folder gained a file the loaded copy lacks, e.g. RND-OE's)."""
        self.start(ensemble_dir)
        info = self.client.model_info()
        if force or info.get("ensemble_version") != version:
            info = self.client.reload(str(Path(ensemble_dir).absolute()), timeout=CALL_TIMEOUT_S)
            if info.get("ensemble_version") != version:
                raise RuntimeError(
                    f"reload: service serves {info.get('ensemble_version')!r} after reloading "
                    f"{ensemble_dir}, expected {version!r}"
                )

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._handle is not None:
            self._handle.stop()
            self._handle = None
