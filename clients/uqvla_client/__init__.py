"""Client SDK for the uqvla inference service. Depends on numpy, httpx and grpcio only."""

from uqvla_client.types import Observation

__all__ = ["Observation"]
