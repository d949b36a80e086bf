"""Observation validation and batching into the tensors the default policy encodes.

Every check raises ``ObservationError(field, message)`` naming the offending field, so the
service can answer INVALID_ARGUMENT with the exact culprit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from uqvla.policies.base import ObservationError
from uqvla.policies.default.config import DefaultPolicyConfig
from uqvla.policies.default.tokenizer import batch_tokens
from uqvla_client.types import Observation


@dataclass
class InputBatch:
    """Raw (unnormalized) model inputs for N observations."""

    images: dict[str, torch.Tensor]  # camera -> uint8 (N, H, W, 3), any H, W
    state: torch.Tensor  # float32 (N, state_dim)
    features: torch.Tensor  # float32 (N, feature_dim)
    token_ids: torch.Tensor  # long (T,) flat ids for EmbeddingBag
    token_offsets: torch.Tensor  # long (N,)


def _vector(value: object, dim: int, name: str, index: int) -> np.ndarray:
    if value is None:
        raise ObservationError(name, f"observation {index}: required ({dim} values), got None")
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise ObservationError(
            name, f"observation {index}: expected numbers, got dtype {arr.dtype}"
        )
    if arr.shape != (dim,):
        raise ObservationError(
            name, f"observation {index}: expected shape ({dim},), got {tuple(arr.shape)}"
        )
    arr = arr.astype(np.float32)
    if not np.isfinite(arr).all():
        raise ObservationError(name, f"observation {index}: contains NaN or Inf")
    return arr


def _image(obs: Observation, camera: str, index: int) -> np.ndarray:
    name = f"observation.images[{camera}]"
    if camera not in obs.images:
        raise ObservationError(
            name, f"observation {index}: camera missing (got {sorted(obs.images)})"
        )
    img = np.asarray(obs.images[camera])
    if img.dtype != np.uint8:
        raise ObservationError(name, f"observation {index}: expected dtype uint8, got {img.dtype}")
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ObservationError(
            name, f"observation {index}: expected shape (H, W, 3), got {tuple(img.shape)}"
        )
    return img


def build_inputs(config: DefaultPolicyConfig, observations: Sequence[Observation]) -> InputBatch:
    """Validate N observations against ``config`` and stack them (images keep their size)."""
    states, feats, texts = [], [], []
    per_cam: dict[str, list[np.ndarray]] = {c: [] for c in config.cameras}
    for i, obs in enumerate(observations):
        if not isinstance(obs, Observation):
            raise ObservationError("observation", f"observation {i}: not an Observation")
        states.append(_vector(obs.state, config.state_dim, "observation.state", i))
        if config.feature_dim > 0:
            feats.append(_vector(obs.features, config.feature_dim, "observation.features", i))
        if not isinstance(obs.instruction, str):
            raise ObservationError("observation.instruction", f"observation {i}: not a string")
        texts.append(obs.instruction if config.uses_language else "")
        for cam in config.cameras:
            per_cam[cam].append(_image(obs, cam, i))
    n = len(observations)
    images: dict[str, torch.Tensor] = {}
    for cam, imgs in per_cam.items():
        shapes = {im.shape for im in imgs}
        if len(shapes) > 1:
            # Mixed sizes in one batch: resize each to the training size up front.
            from uqvla.policies.default.encoders import resize_uint8

            imgs = [
                resize_uint8(torch.from_numpy(im)[None], config.image_size)[0].numpy()
                for im in imgs
            ]
        images[cam] = (
            torch.from_numpy(np.stack(imgs))
            if imgs
            else torch.zeros((0, *config.image_size, 3), dtype=torch.uint8)
        )
    ids, offsets = batch_tokens(texts, config.vocab_size, config.max_tokens)
    return InputBatch(
        images=images,
        state=torch.from_numpy(np.stack(states)) if states else torch.zeros(n, config.state_dim),
        features=torch.from_numpy(np.stack(feats)) if feats else torch.zeros(n, config.feature_dim),
        token_ids=ids,
        token_offsets=offsets,
    )
