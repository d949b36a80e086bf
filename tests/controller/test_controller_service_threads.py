"""The embedded service runs torch at ``service.torch_threads`` intra-op threads.

On the 2-core machine a batch of 4 low-dim observations cost 107 ms of CPU at 2 threads and
68 ms at 1 for 54 vs 68 ms of wall time, with the same scores bit for bit
(`bench/engine_threads.py`); beside sim workers and member processes the second thread's CPU
is taken from them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from uqvla.controller.config import ServiceConfig
from uqvla.controller.service_link import ServiceLink
from uqvla.ensemble import make_random_ensemble, save_ensemble
from uqvla.policies.default import DefaultPolicyConfig
from uqvla_client.types import Observation

POLICY = DefaultPolicyConfig(
    chunk_len=4, cameras=(), feature_dim=14, context_dim=16, hidden_dim=32, num_blocks=1
)


@pytest.mark.parametrize("threads", [1, 2])
def test_the_embedded_service_scores_at_the_configured_torch_threads(
    tmp_path: Path, threads: int
) -> None:
    before = torch.get_num_threads()
    ens = make_random_ensemble(2, config=POLICY)
    save_ensemble(ens.members, tmp_path / "v0", version="v0")
    link = ServiceLink(
        ServiceConfig(num_samples=2, num_steps=3, torch_threads=threads),
        tmp_path / "service.sqlite",
    )
    seen: list[int] = []
    try:
        link.start(tmp_path / "v0")
        engine = link._handle.services.engine
        real = engine._score_fn

        def score_fn(*args, **kwargs):  # runs on the engine's own thread
            seen.append(torch.get_num_threads())
            return real(*args, **kwargs)

        engine._score_fn = score_fn
        rng = np.random.default_rng(0)
        obs = Observation(
            state=rng.normal(size=8).astype(np.float32),
            features=rng.normal(size=14).astype(np.float32),
            instruction="lift the cube",
        )
        result = link.client.act(obs, seed=3)
        assert np.isfinite(result.vfd)
    finally:
        link.close()
        torch.set_num_threads(before)  # process-wide: leave the next test torch's default
    assert seen == [threads]


def test_torch_threads_must_be_positive() -> None:
    with pytest.raises(ValidationError, match="torch_threads"):
        ServiceConfig(torch_threads=0)
    assert ServiceConfig().torch_threads is None  # torch's own default unless a config says
