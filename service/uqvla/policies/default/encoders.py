"""Small encoders: a shared CNN for camera images, hashed-bag language, sinusoidal flow time."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def resize_uint8(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> uint8 (N, size[0], size[1], 3).

    Shrinking uses area averaging (no aliasing; exact for integer factors), growing bilinear.
    """
    if tuple(images.shape[1:3]) == tuple(size):
        return images
    x = images.permute(0, 3, 1, 2).float()
    if images.shape[1] >= size[0] and images.shape[2] >= size[1]:
        x = F.interpolate(x, size=size, mode="area")
    else:
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()


class ImageEncoder(nn.Module):
    """Stride-2 conv stages + global average pooling -> one vector per image.

    The same weights serve every camera; a learned camera embedding tells them apart.
    """

    def __init__(self, channels: tuple[int, ...], out_dim: int, num_cameras: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [
                nn.Conv2d(c_in, c, k, stride=2, padding=k // 2),
                nn.GroupNorm(1, c),
                nn.SiLU(),
            ]
            c_in = c
        self.conv = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, out_dim)
        self.camera_embed = nn.Embedding(max(num_cameras, 1), out_dim)

    def forward(self, images: torch.Tensor, camera_index: int) -> torch.Tensor:
        """uint8 (N, H, W, 3) -> (N, out_dim)."""
        x = images.permute(0, 3, 1, 2).float() / 127.5 - 1.0
        h = self.conv(x).mean(dim=(2, 3))
        return self.proj(h) + self.camera_embed.weight[camera_index]


class LanguageEncoder(nn.Module):
    """Mean of hashed n-gram embeddings (an empty instruction encodes to zeros)."""

    def __init__(self, vocab_size: int, out_dim: int) -> None:
        super().__init__()
        self.bag = nn.EmbeddingBag(vocab_size, out_dim, mode="mean", padding_idx=0)

    def forward(self, ids: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        return self.bag(ids, offsets)


def sinusoidal_embedding(s: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer-style features of flow time s in [0, 1]: (...,) -> (..., dim)."""
    half = dim // 2
    freqs = torch.exp(
        -math.log(1000.0) * torch.arange(half, dtype=torch.float32, device=s.device) / max(half, 1)
    )
    angles = (s.float() * 1000.0)[..., None] * freqs
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)
