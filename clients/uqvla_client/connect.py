"""``connect(url)``: pick the transport from the URL scheme."""

from __future__ import annotations

from urllib.parse import urlsplit

from uqvla_client.grpc_client import AsyncGrpcClient, GrpcClient
from uqvla_client.http_client import AsyncHttpClient, HttpClient
from uqvla_client.retry import RetryPolicy

SCHEMES = ("http", "https", "grpc", "grpcs")


def _split(url: str) -> tuple[str, str]:
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES:
        raise ValueError(
            f"url: scheme must be one of {', '.join(s + '://' for s in SCHEMES)}; got {url!r}"
        )
    if not parts.netloc:
        raise ValueError(f"url: missing host:port in {url!r}")
    if scheme.startswith("grpc") and parts.path not in ("", "/"):
        raise ValueError(f"url: a gRPC url has no path; got {url!r}")
    return scheme, parts.netloc


def connect(
    url: str,
    *,
    token: str | None = None,
    timeout: float | None = 10.0,
    retry: RetryPolicy | None = None,
) -> HttpClient | GrpcClient:
    """A blocking client for ``http://``, ``https://``, ``grpc://`` (plaintext) or ``grpcs://`` (TLS)."""
    scheme, netloc = _split(url)
    if scheme in ("http", "https"):
        return HttpClient(url, token=token, timeout=timeout, retry=retry)
    return GrpcClient(netloc, token=token, timeout=timeout, retry=retry, secure=scheme == "grpcs")


def connect_async(
    url: str,
    *,
    token: str | None = None,
    timeout: float | None = 10.0,
    retry: RetryPolicy | None = None,
) -> AsyncHttpClient | AsyncGrpcClient:
    """The asyncio twin of :func:`connect` (call it inside the running event loop)."""
    scheme, netloc = _split(url)
    if scheme in ("http", "https"):
        return AsyncHttpClient(url, token=token, timeout=timeout, retry=retry)
    return AsyncGrpcClient(
        netloc, token=token, timeout=timeout, retry=retry, secure=scheme == "grpcs"
    )
