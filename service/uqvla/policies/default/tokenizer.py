"""A download-free tokenizer: hashed word unigrams + bigrams.

Instructions in this project are short templated sentences ("put the bowl on the plate"), so a
bag of hashed n-grams is enough to tell tasks apart, and it needs no vocabulary file. The hash
is crc32 (stable across processes and Python versions, unlike ``hash``).
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Sequence

import torch

_WORD = re.compile(r"[a-z0-9]+")


def tokenize(text: str, vocab_size: int, max_tokens: int) -> list[int]:
    """Ids in [1, vocab_size) for the words and word pairs of ``text`` (0 is never used)."""
    words = _WORD.findall(text.lower())
    grams = words + [f"{a} {b}" for a, b in zip(words, words[1:], strict=False)]
    ids = [1 + zlib.crc32(g.encode("utf-8")) % (vocab_size - 1) for g in grams]
    return ids[:max_tokens]


def batch_tokens(
    texts: Sequence[str], vocab_size: int, max_tokens: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat ids + offsets for ``nn.EmbeddingBag`` (an empty text gives an empty bag)."""
    flat: list[int] = []
    offsets: list[int] = []
    for text in texts:
        offsets.append(len(flat))
        flat.extend(tokenize(text, vocab_size, max_tokens))
    return torch.tensor(flat, dtype=torch.long), torch.tensor(offsets, dtype=torch.long)
