"""Server configuration, parsed once at the entry point and passed down.

See docs/architecture.md "Configuration".

Every field can come from the environment with the ``UQVLA_`` prefix (``UQVLA_TOKEN``,
``UQVLA_HTTP_PORT`` ...) or from ``uqvla serve`` flags. The object is frozen; a changed
setting means a new object.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from uqvla.names import NOISE_MODES

LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a DNS name other than localhost: assume it is reachable from outside


class DashboardSettings(BaseSettings):
    """The operator page's settings; env ``UQVLA_DASHBOARD_RUNS_DIR`` / ``_CAMERA``."""

    model_config = SettingsConfigDict(env_prefix="UQVLA_DASHBOARD_", frozen=True, extra="forbid")

    runs_dir: Path | None = Field(
        None, description="controller runs folder holding round_XXX/manifest.json"
    )
    camera: str = Field("agentview", description="camera shown for candidates and queries")


class ServerSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="UQVLA_", frozen=True, extra="forbid")

    ensemble_dir: Path | None = Field(None, description="ensemble directory loaded at start")
    host: str = "127.0.0.1"
    http_port: int = Field(8000, ge=0, le=65535, description="0 = ephemeral")
    grpc_port: int = Field(50051, ge=0, le=65535, description="0 = ephemeral")
    enable_http: bool = True
    enable_grpc: bool = True
    db_path: Path | None = Field(None, description="SQLite file; None = in-memory (tests)")
    token: str | None = Field(None, description="bearer token guarding mutating calls")
    allow_insecure_bind: bool = False
    allowed_hosts: tuple[str, ...] = Field(
        (),
        description="extra names accepted in the HTTP Host header (any port), e.g. the name "
        "a reverse proxy forwards; loopback names and the bound address are always accepted",
    )
    http_header_timeout_s: float = Field(
        10.0, gt=0, description="a request head not complete by then gets 408 and is closed"
    )
    http_body_timeout_s: float = Field(
        30.0, gt=0, description="a request body not complete by then is cut (connection closed)"
    )

    # engine
    max_batch: int = Field(16, ge=1, description="observations per ensemble pass")
    max_wait_ms: float = Field(5.0, ge=0.0, description="how long a batch waits to fill")
    max_queue: int = Field(256, ge=1, description="queued observations before 503")
    request_timeout_s: float = Field(30.0, gt=0, description="deadline when the client sets none")
    retry_after_s: float = Field(1.0, gt=0, description="Retry-After sent with 'queue full'")

    # request limits (both front ends)
    max_request_bytes: int = Field(16 * 1024 * 1024, ge=1024)
    # 64: the largest ScoreVFD batch worth sending in one call; larger batches only make one
    # caller's pass longer for everyone (pools are scored server-side through ScorePool).
    max_observations_per_request: int = Field(64, ge=1)
    max_pool_candidates: int = Field(10_000, ge=1)
    # Caps on what one request may ask for (issue 11: one unauthenticated call must not stall
    # everyone). A call costs about B x N_s velocity evaluations per observation per member;
    # clients and the controller send the defaults (B = 5, N_s = 10); the caps allow 2x each.
    # Measured on the default policy config, M = 2, one torch thread, shared CPU (score_batch
    # medians): default act 20.5 ms; act at both caps 45.9 ms (2.2x); at the caps with every
    # estimator 175 ms (8.5x; ACE's 32 samples dominate); the controller's 64-observation
    # default score 437 ms, and at the caps with every estimator 4.2 s. A pass nobody waits
    # for any more is abandoned between Euler steps (engine), so a short deadline bounds it.
    # They bound explicit request values only: the server's own defaults are always allowed.
    max_num_samples: int = Field(10, ge=1, le=256, description="largest B a request may ask for")
    max_num_steps: int = Field(20, ge=1, le=1000, description="largest N_s a request may ask for")
    # Inputs further than this many training standard deviations from the training mean
    # (the policy's own normalisation stats) are refused: no sensor reads 1e6 sigma off, while
    # absurd values (1e18, 1e20) saturate the network and give NaN or meaningless scores.
    max_input_z: float = Field(1e6, gt=0, description="largest |z| of a state / feature value")

    # model loading: reload only accepts ensemble folders under these roots (symlinks and ..
    # resolved first); empty = the served ensemble's parent folder
    ensemble_roots: tuple[Path, ...] = Field(
        (), description="folders reload may load ensembles from (default: --ensemble's parent)"
    )

    # sampling defaults (docs/method.md §2: B = 5, N_s = 10)
    num_samples: int = Field(5, ge=1, le=256)
    num_steps: int = Field(10, ge=1, le=1000)
    noise_mode: str = "two_way"

    torch_threads: int | None = Field(
        None,
        ge=1,
        description="torch intra-op threads (process-wide); 1 is much faster on a shared or "
        "oversubscribed CPU, None keeps torch's default",
    )
    log_json: bool = True
    # One INFO line per request (method/RPC, code, ms, request id) for this fraction of the
    # answered-OK requests; every error is logged. 0.1 keeps a 100 Hz robot loop's log small.
    access_log_sample: float = Field(
        0.1, ge=0.0, le=1.0, description="fraction of OK requests in the INFO access log"
    )
    # Built with the server's settings, from its own UQVLA_DASHBOARD_* variables (a nested
    # settings object reads its environment when it is created), or passed in explicitly.
    dashboard: DashboardSettings = Field(default_factory=DashboardSettings)

    @model_validator(mode="after")
    def _refuse_open_bind_without_token(self) -> ServerSettings:
        if not is_loopback(self.host) and not self.token and not self.allow_insecure_bind:
            raise ValueError(
                f"host={self.host!r} is not loopback and no token is set: set UQVLA_TOKEN "
                "(--token) or pass --allow-insecure-bind to serve without authentication"
            )
        if self.noise_mode not in NOISE_MODES:
            raise ValueError(
                f"noise_mode must be one of {', '.join(NOISE_MODES)}, got {self.noise_mode!r}"
            )
        return self
