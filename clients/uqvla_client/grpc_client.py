"""gRPC transport over the generated ``UncertaintyService`` stubs (sync and grpc.aio)."""

from __future__ import annotations

import asyncio
import random
import threading
from collections.abc import AsyncIterator, Iterator
from typing import Any

import grpc
import grpc.aio

from uqvla_client.api import AsyncApi, SyncApi
from uqvla_client.calls import Call
from uqvla_client.convert import message_to_python
from uqvla_client.errors import ServiceError, error_from_grpc
from uqvla_client.retry import RetryPolicy, run_with_retries, run_with_retries_async
from uqvla_client.v1 import uncertainty_pb2 as pb
from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc

MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # a batch of 128x128 camera pairs is well under this
CHANNEL_OPTIONS = (
    ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
    # After a failed connect, grpc-core fails RPCs fast until its own reconnect backoff
    # (default 1 s, growing to 120 s) expires; keep it on the scale of RetryPolicy so the
    # SDK's retries actually reach a server that has come back.
    ("grpc.initial_reconnect_backoff_ms", 100),
    ("grpc.min_reconnect_backoff_ms", 100),
    ("grpc.max_reconnect_backoff_ms", 2000),
)

# grpc.health.v1.Health/Check, called without the grpcio-health-checking package: the request
# with an empty service name encodes to b"", the reply is field 1 (enum ServingStatus, varint).
HEALTH_CHECK_METHOD = "/grpc.health.v1.Health/Check"
HEALTH_SERVING = 1


def health_status_from_bytes(data: bytes) -> int:
    """ServingStatus from a serialized HealthCheckResponse (0 UNKNOWN when the field is absent)."""
    status, pos = 0, 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        field_number, wire_type = key >> 3, key & 7
        if wire_type != 0:
            raise ValueError(f"health reply: unexpected wire type {wire_type}")
        value, pos = _varint(data, pos)
        if field_number == 1:
            status = value
    return status


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        if pos >= len(data):
            raise ValueError("health reply: truncated varint")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


def _metadata(token: str | None) -> tuple[tuple[str, str], ...]:
    return (("authorization", f"Bearer {token}"),) if token else ()


def _rpc_error(exc: grpc.RpcError) -> ServiceError:
    code = exc.code() if hasattr(exc, "code") else None
    name = code.name if code is not None else "UNKNOWN"
    details = exc.details() if hasattr(exc, "details") else str(exc)
    trailing = exc.trailing_metadata() if hasattr(exc, "trailing_metadata") else None
    return error_from_grpc(name, details, trailing)


def _channel_credentials(secure: bool, root_certificates: bytes | None):
    return grpc.ssl_channel_credentials(root_certificates) if secure else None


class GrpcClient(SyncApi):
    """Blocking gRPC client. ``target`` is "host:port"; ``secure`` switches on TLS."""

    def __init__(
        self,
        target: str,
        *,
        token: str | None = None,
        timeout: float | None = 10.0,
        retry: RetryPolicy | None = None,
        secure: bool = False,
        root_certificates: bytes | None = None,
    ) -> None:
        self.target = target
        self.timeout = timeout
        self.retry = retry or RetryPolicy()
        self._rng = random.Random()
        self._metadata = _metadata(token)
        creds = _channel_credentials(secure, root_certificates)
        self._channel = (
            grpc.secure_channel(target, creds, options=CHANNEL_OPTIONS)
            if creds
            else grpc.insecure_channel(target, options=CHANNEL_OPTIONS)
        )
        self._stub = pb_grpc.UncertaintyServiceStub(self._channel)

    def _run(self, call: Call, timeout: float | None) -> Any:
        method = getattr(self._stub, call.rpc)

        def attempt(remaining: float | None):
            try:
                return method(call.request, timeout=remaining, metadata=self._metadata)
            except grpc.RpcError as exc:
                raise _rpc_error(exc) from None

        reply = run_with_retries(
            attempt,
            idempotent=call.idempotent,
            timeout=self.timeout if timeout is None else timeout,
            policy=self.retry,
            rng=self._rng,
        )
        return call.decode(reply)

    def health(self, *, timeout: float | None = None) -> bool:
        """True when the standard grpc.health.v1 service reports SERVING."""
        check = self._channel.unary_unary(HEALTH_CHECK_METHOD)
        try:
            reply = check(
                b"", timeout=self.timeout if timeout is None else timeout, metadata=self._metadata
            )
        except grpc.RpcError:
            return False
        return health_status_from_bytes(reply) == HEALTH_SERVING

    def watch(
        self, episode_id: str = "", task_id: str = "", *, timeout: float | None = None
    ) -> Iterator[dict]:
        """Follow WatchScores: one dict per ScoreEvent. ``timeout`` bounds the wait for each
        next event (None: follow until the server ends the stream); then the iterator ends."""
        stream = self._stub.WatchScores(
            pb.WatchScoresRequest(episode_id=episode_id, task_id=task_id), metadata=self._metadata
        )
        idle = _IdleCanceller(stream, timeout)
        try:
            idle.arm()
            for event in stream:
                idle.arm()
                yield message_to_python(event)
        except grpc.RpcError as exc:
            if not idle.fired:
                raise _rpc_error(exc) from None
        finally:
            idle.disarm()
            stream.cancel()

    def close(self) -> None:
        self._channel.close()


class _IdleCanceller:
    """Cancels a server stream when no message arrived for ``timeout`` seconds."""

    def __init__(self, stream, timeout: float | None) -> None:
        self._stream = stream
        self._timeout = timeout
        self._timer: threading.Timer | None = None
        self.fired = False

    def _fire(self) -> None:
        self.fired = True
        self._stream.cancel()

    def arm(self) -> None:
        self.disarm()
        if self._timeout is not None:
            self._timer = threading.Timer(self._timeout, self._fire)
            self._timer.daemon = True
            self._timer.start()

    def disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class AsyncGrpcClient(AsyncApi):
    """grpc.aio client with the same methods as :class:`GrpcClient`, awaitable.

    Create it inside the event loop that will use it (grpc.aio channels are loop-bound).
    """

    def __init__(
        self,
        target: str,
        *,
        token: str | None = None,
        timeout: float | None = 10.0,
        retry: RetryPolicy | None = None,
        secure: bool = False,
        root_certificates: bytes | None = None,
    ) -> None:
        self.target = target
        self.timeout = timeout
        self.retry = retry or RetryPolicy()
        self._rng = random.Random()
        self._metadata = _metadata(token)
        creds = _channel_credentials(secure, root_certificates)
        self._channel = (
            grpc.aio.secure_channel(target, creds, options=CHANNEL_OPTIONS)
            if creds
            else grpc.aio.insecure_channel(target, options=CHANNEL_OPTIONS)
        )
        self._stub = pb_grpc.UncertaintyServiceStub(self._channel)

    async def _run(self, call: Call, timeout: float | None) -> Any:
        method = getattr(self._stub, call.rpc)

        async def attempt(remaining: float | None):
            try:
                return await method(call.request, timeout=remaining, metadata=self._metadata)
            except grpc.RpcError as exc:
                raise _rpc_error(exc) from None

        reply = await run_with_retries_async(
            attempt,
            idempotent=call.idempotent,
            timeout=self.timeout if timeout is None else timeout,
            policy=self.retry,
            rng=self._rng,
        )
        return call.decode(reply)

    async def health(self, *, timeout: float | None = None) -> bool:
        check = self._channel.unary_unary(HEALTH_CHECK_METHOD)
        try:
            reply = await check(
                b"", timeout=self.timeout if timeout is None else timeout, metadata=self._metadata
            )
        except grpc.RpcError:
            return False
        return health_status_from_bytes(reply) == HEALTH_SERVING

    async def watch(
        self, episode_id: str = "", task_id: str = "", *, timeout: float | None = None
    ) -> AsyncIterator[dict]:
        stream = self._stub.WatchScores(
            pb.WatchScoresRequest(episode_id=episode_id, task_id=task_id), metadata=self._metadata
        )
        try:
            while True:
                try:
                    event = await asyncio.wait_for(stream.read(), timeout)
                except asyncio.TimeoutError:  # noqa: UP041 - builtin alias only from 3.11
                    return
                if event is grpc.aio.EOF:
                    return
                yield message_to_python(event)
        except grpc.RpcError as exc:
            raise _rpc_error(exc) from None
        finally:
            stream.cancel()

    async def close(self) -> None:
        await self._channel.close()
