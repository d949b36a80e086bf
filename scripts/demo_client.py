"""Client calls against a running uqvla service, as a robot and an operator would.

Uses only the client SDK (no torch): model info, `act` over gRPC and HTTP with the same seed,
`score` for a batch, a candidate pool registered and a SAVE selection over it.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uqvla_client import Observation, connect


def wait_ready(url: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with connect(url, timeout=2.0) as c:
                if c.health():
                    return
        except Exception:  # noqa: BLE001 - not up yet
            pass
        time.sleep(0.5)
    raise SystemExit(f"service at {url} not ready after {timeout_s:.0f} s")


def observation(info: dict, rng: np.random.Generator, task: str, instruction: str) -> Observation:
    h, w = (info.get("image_size") or [128, 128])[:2]
    images = {cam: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for cam in info["cameras"]}
    feats = info.get("feature_dim", 0)
    return Observation(
        state=rng.normal(size=info["state_dim"]).astype(np.float32),
        instruction=instruction,
        images=images,
        features=rng.normal(size=feats).astype(np.float32) if feats else None,
        task_id=task,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--grpc", default="grpc://127.0.0.1:50051")
    p.add_argument("--http", default="http://127.0.0.1:8000")
    p.add_argument("--token", default=None)
    p.add_argument("--wait", type=float, default=300.0)
    args = p.parse_args()

    wait_ready(args.http, args.wait)
    rng = np.random.default_rng(0)
    with connect(args.grpc, token=args.token) as g, connect(args.http, token=args.token) as h:
        info = g.model_info()
        print(
            "model:",
            json.dumps(
                {
                    k: info[k]
                    for k in (
                        "ensemble_version",
                        "num_members",
                        "chunk_len",
                        "action_dim",
                        "cameras",
                    )
                }
            ),
        )
        obs = observation(info, rng, "demo/lift", "lift the red cube")
        a_grpc, a_http = g.act(obs, seed=7), h.act(obs, seed=7)
        print(
            f"act over gRPC: actions {a_grpc.actions.shape}, VFD {a_grpc.vfd:.5f}, "
            f"{a_grpc.timings['total_ms']:.1f} ms; over HTTP: VFD {a_http.vfd:.5f}"
        )
        batch = [observation(info, rng, "demo/lift", "lift the red cube") for _ in range(4)]
        rows = g.score(batch, seed=1, estimators=("action_l2", "gu"))
        print("score:", [{k: round(v, 4) for k, v in r.items()} for r in rows])
        tasks = {
            "demo/lift": "lift the red cube",
            "demo/stack": "stack the red cube on the green cube",
            "demo/push": "push the blue cube to the left",
        }
        cands = [
            {
                "candidate_id": f"{t}-{i:02d}",
                "task_id": t,
                "init_state_id": str(i),
                "observation": observation(info, rng, t, instr),
            }
            for t, instr in tasks.items()
            for i in range(4)
        ]
        g.register_pool("demo-pool", cands, task_instructions=tasks)
        sel = g.select_queries("demo-pool", 3, tau=2.5, seed=0, strategy="save", commit=False)
        print("SAVE task weights:", {k: round(v, 3) for k, v in sel["task_weights"].items()})
        print(
            "queries:",
            [(q["task_id"], q["candidate_id"], round(q["score"], 4)) for q in sel["queries"]],
        )


if __name__ == "__main__":
    main()
