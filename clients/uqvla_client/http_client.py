"""HTTP transport (httpx): JSON bodies in the proto3 JSON mapping, SSE for ``watch``."""

from __future__ import annotations

import json
import random
from collections.abc import AsyncIterator, Iterator
from typing import Any

import httpx
from google.protobuf import json_format
from google.protobuf.message import Message

from uqvla_client.api import AsyncApi, SyncApi
from uqvla_client.calls import Call
from uqvla_client.codec import to_json_dict
from uqvla_client.convert import message_to_python
from uqvla_client.errors import ServiceError, error_from_http
from uqvla_client.retry import RetryPolicy, run_with_retries, run_with_retries_async
from uqvla_client.sse import SseParser
from uqvla_client.v1 import uncertainty_pb2 as pb

USER_AGENT = "uqvla-client/0.1"
# The HTTP analogue of a gRPC deadline: the server stops waiting for the batcher after it.
TIMEOUT_HEADER = "x-request-timeout"


def _headers(token: str | None) -> dict[str, str]:
    headers = {"User-Agent": USER_AGENT, "Accept": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return headers


def _request_kwargs(call: Call, timeout: float | None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"timeout": timeout}
    if timeout is not None:
        kwargs["headers"] = {TIMEOUT_HEADER: f"{max(timeout, 1e-3):.3f}"}
    if call.http_method == "GET":
        kwargs["params"] = {k: v for k, v in call.http_query.items() if v}
    else:
        kwargs["json"] = to_json_dict(call.request)
    return kwargs


def _parse_reply(response: httpx.Response, response_type: type[Message]) -> Message:
    if response.status_code >= 400:
        raise error_from_http(response.status_code, response.content, response.headers)
    try:
        # Unknown fields are ignored so an older client keeps working against a newer server.
        return json_format.ParseDict(response.json(), response_type(), ignore_unknown_fields=True)
    except (ValueError, json_format.ParseError) as exc:
        raise ServiceError(
            "INTERNAL", "", f"malformed {response_type.__name__} reply: {exc}"
        ) from None


def _transport_error(exc: httpx.HTTPError) -> ServiceError:
    # Same codes gRPC would report for the same failure, so retry rules match across transports.
    if isinstance(exc, httpx.TimeoutException):
        return ServiceError("DEADLINE_EXCEEDED", "", f"{type(exc).__name__}: {exc}")
    return ServiceError("UNAVAILABLE", "", f"{type(exc).__name__}: {exc}")


def _event_dict(data: str) -> dict:
    try:
        msg = json_format.ParseDict(json.loads(data), pb.ScoreEvent(), ignore_unknown_fields=True)
    except (ValueError, json_format.ParseError) as exc:
        raise ServiceError("INTERNAL", "", f"malformed ScoreEvent in the stream: {exc}") from None
    return message_to_python(msg)


def _watch_params(episode_id: str, task_id: str) -> dict[str, str]:
    return {k: v for k, v in (("episode_id", episode_id), ("task_id", task_id)) if v}


class HttpClient(SyncApi):
    """Blocking HTTP client. ``timeout`` is the default per-call deadline in seconds."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str | None = None,
        timeout: float | None = 10.0,
        retry: RetryPolicy | None = None,
        verify: bool | str = True,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.timeout = timeout
        self.retry = retry or RetryPolicy()
        self._rng = random.Random()
        self._http = httpx.Client(base_url=self.base_url, headers=_headers(token), verify=verify)

    def _run(self, call: Call, timeout: float | None) -> Any:
        def attempt(remaining: float | None) -> Message:
            try:
                response = self._http.request(
                    call.http_method, call.http_path, **_request_kwargs(call, remaining)
                )
            except httpx.HTTPError as exc:
                raise _transport_error(exc) from None
            return _parse_reply(response, call.response_type)

        reply = run_with_retries(
            attempt,
            idempotent=call.idempotent,
            timeout=self.timeout if timeout is None else timeout,
            policy=self.retry,
            rng=self._rng,
        )
        return call.decode(reply)

    def health(self, *, timeout: float | None = None) -> bool:
        """True when the server answers ``/readyz`` with 200 (live and an ensemble loaded)."""
        try:
            response = self._http.get(
                "/readyz", timeout=self.timeout if timeout is None else timeout
            )
        except httpx.HTTPError:
            return False
        return response.status_code == 200

    def watch(
        self, episode_id: str = "", task_id: str = "", *, timeout: float | None = None
    ) -> Iterator[dict]:
        """Follow ``/v1/events`` (SSE): one dict per ScoreEvent, optionally filtered.

        ``timeout`` bounds the wait for each next event (None: follow until the server closes);
        when it passes without an event the iterator simply ends.
        """
        stream_timeout = httpx.Timeout(self.timeout, read=timeout)
        params = _watch_params(episode_id, task_id)
        headers = {"Accept": "text/event-stream"}
        try:
            with self._http.stream(
                "GET", "/v1/events", params=params, headers=headers, timeout=stream_timeout
            ) as response:
                if response.status_code >= 400:
                    response.read()
                    raise error_from_http(response.status_code, response.content, response.headers)
                parser = SseParser()
                for line in response.iter_lines():
                    event = parser.feed(line)
                    if event is not None:
                        yield _event_dict(event.data)
        except httpx.ReadTimeout:
            return
        except httpx.HTTPError as exc:
            raise _transport_error(exc) from None

    def close(self) -> None:
        self._http.close()


class AsyncHttpClient(AsyncApi):
    """asyncio HTTP client with the same methods as :class:`HttpClient`, awaitable."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str | None = None,
        timeout: float | None = 10.0,
        retry: RetryPolicy | None = None,
        verify: bool | str = True,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.timeout = timeout
        self.retry = retry or RetryPolicy()
        self._rng = random.Random()
        self._http = httpx.AsyncClient(
            base_url=self.base_url, headers=_headers(token), verify=verify
        )

    async def _run(self, call: Call, timeout: float | None) -> Any:
        async def attempt(remaining: float | None) -> Message:
            try:
                response = await self._http.request(
                    call.http_method, call.http_path, **_request_kwargs(call, remaining)
                )
            except httpx.HTTPError as exc:
                raise _transport_error(exc) from None
            return _parse_reply(response, call.response_type)

        reply = await run_with_retries_async(
            attempt,
            idempotent=call.idempotent,
            timeout=self.timeout if timeout is None else timeout,
            policy=self.retry,
            rng=self._rng,
        )
        return call.decode(reply)

    async def health(self, *, timeout: float | None = None) -> bool:
        try:
            response = await self._http.get(
                "/readyz", timeout=self.timeout if timeout is None else timeout
            )
        except httpx.HTTPError:
            return False
        return response.status_code == 200

    async def watch(
        self, episode_id: str = "", task_id: str = "", *, timeout: float | None = None
    ) -> AsyncIterator[dict]:
        stream_timeout = httpx.Timeout(self.timeout, read=timeout)
        params = _watch_params(episode_id, task_id)
        headers = {"Accept": "text/event-stream"}
        try:
            async with self._http.stream(
                "GET", "/v1/events", params=params, headers=headers, timeout=stream_timeout
            ) as response:
                if response.status_code >= 400:
                    await response.aread()
                    raise error_from_http(response.status_code, response.content, response.headers)
                parser = SseParser()
                async for line in response.aiter_lines():
                    event = parser.feed(line)
                    if event is not None:
                        yield _event_dict(event.data)
        except httpx.ReadTimeout:
            return
        except httpx.HTTPError as exc:
            raise _transport_error(exc) from None

    async def close(self) -> None:
        await self._http.aclose()
