"""Bearer-token check shared by both front ends (mutating calls only)."""

from __future__ import annotations

import hmac

from uqvla.server.errors import PermissionDenied, Unauthenticated


def check_bearer(expected: str | None, header_value: str | None) -> None:
    """No token configured: open. Missing -> UNAUTHENTICATED; wrong -> PERMISSION_DENIED."""
    if not expected:
        return
    if not header_value:
        raise Unauthenticated(
            "this call needs 'Authorization: Bearer <token>'", field="authorization"
        )
    scheme, _, presented = header_value.partition(" ")
    if scheme.lower() != "bearer" or not presented:
        raise Unauthenticated("expected 'Authorization: Bearer <token>'", field="authorization")
    if not hmac.compare_digest(presented.strip().encode(), expected.encode()):
        raise PermissionDenied("invalid token", field="authorization")
