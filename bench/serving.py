"""Serving overhead and batching throughput, side by side, in one run.

1. Latency for one observation with two 128x128 cameras, sequential calls:
   in-process ``engine.submit`` (called on the server's event loop) vs a gRPC round trip vs
   an HTTP round trip (targets: gRPC <= 1.3x, HTTP <= 1.6x the in-process time).
2. Throughput with 8 concurrent closed-loop gRPC client processes: batching on (max_batch=16) vs
   max_batch=1 (target >= 3x).

The ensemble is the default policy architecture (M = 2, H = 50, two 128x128 cameras) with
random weights: compute cost is the same as a trained one. Latency clients share the server's
process (loopback); throughput clients are separate processes, as robots would be.

    .venv/bin/python bench/serving.py [--model default|embedded|small] [--device cuda] [--torch-threads 1]
        [--reps 30] [--calls 25] [--json out.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import time
from typing import Any

import grpc
import numpy as np

# The client side imports only the SDK's pieces (no torch): throughput clients run as separate
# processes (``--client-worker``) so they do not share the server's interpreter lock.
from uqvla_client import codec
from uqvla_client.types import Observation
from uqvla_client.v1 import uncertainty_pb2 as pb
from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc


def _observation(rng: np.random.Generator) -> Observation:
    return Observation(
        state=rng.normal(size=8).astype(np.float32),
        instruction="put both the alphabet soup and the tomato sauce in the basket",
        images={
            c: rng.integers(0, 256, (128, 128, 3), dtype=np.uint8) for c in ("agentview", "wrist")
        },
    )


def _request(obs: Observation, seed: int) -> pb.ActRequest:
    return pb.ActRequest(
        observation=codec.observation_to_pb(obs),
        options=pb.SamplingOptions(seed=seed, has_seed=True),
    )


def latency(handle: Any, settings: Any, reps: int) -> dict[str, float]:
    import httpx
    from tqdm import tqdm

    from uqvla.server.engine import ScoreOptions

    obs = _observation(np.random.default_rng(0))
    req = _request(obs, 1)
    engine = handle.services.engine
    opts = ScoreOptions(num_samples=settings.num_samples, num_steps=settings.num_steps)

    def in_process(i: int) -> None:
        fut = asyncio.run_coroutine_threadsafe(engine.submit([obs], [i], opts, 60), handle._loop)
        fut.result()

    channel = grpc.insecure_channel(handle.grpc_address)
    stub = pb_grpc.UncertaintyServiceStub(channel)
    client = httpx.Client(base_url=handle.http_url, timeout=60)

    def over_grpc(i: int) -> None:
        req.options.seed = i
        codec.tensor_from_pb(stub.Act(req, timeout=60).actions)

    def over_http(i: int) -> None:
        req.options.seed = i  # client-side JSON encoding and decoding are part of the trip
        body = json.dumps(codec.to_json_dict(req))
        r = client.post("/v1/act", content=body, headers={"content-type": "application/json"})
        r.raise_for_status()
        codec.tensor_from_pb(codec.from_json_dict(r.json(), pb.ActResponse).actions)

    # interleave call by call, rotating the order, so drift in machine load hits all alike
    fns = {"in_process_ms": in_process, "grpc_ms": over_grpc, "http_ms": over_http}
    out: dict[str, list[float]] = {k: [] for k in fns}
    names = list(fns)
    for i in tqdm(range(reps + 2), desc="latency"):
        for name in names[i % 3 :] + names[: i % 3]:
            t0 = time.perf_counter()
            fns[name](i)
            if i >= 2:  # the first two rounds warm up connections and allocators
                out[name].append((time.perf_counter() - t0) * 1000)
    channel.close()
    client.close()
    # medians, and minima (least disturbed by other processes on a shared machine)
    res = {k: statistics.median(v) for k, v in out.items()}
    res.update({k.replace("_ms", "_min_ms"): min(v) for k, v in out.items()})
    for t in ("grpc", "http"):
        res[f"{t}_ratio"] = res[f"{t}_ms"] / res["in_process_ms"]
        res[f"{t}_ratio_min"] = res[f"{t}_min_ms"] / res["in_process_min_ms"]
    return res


def client_worker(address: str, index: int, calls: int) -> None:
    """One closed-loop client process: warm up, say ready, wait for 'go', run, report JSON."""
    rng = np.random.default_rng(1000 + index)
    reqs = [_request(_observation(rng), index * calls + i) for i in range(calls)]
    with grpc.insecure_channel(address) as ch:
        stub = pb_grpc.UncertaintyServiceStub(ch)
        stub.Act(reqs[0], timeout=600)  # connection + first pass
        print("ready", flush=True)
        sys.stdin.readline()
        sizes = []
        for req in reqs:
            sizes.append(stub.Act(req, timeout=600).timings.batch_size)
        print(json.dumps({"end": time.time(), "batch_sizes": sizes}), flush=True)


def throughput(handle: Any, clients: int, calls: int) -> dict[str, float]:
    """``clients`` closed-loop gRPC client processes; requests/s from 'go' to the last answer."""
    cmd = [sys.executable, __file__, "--client-worker", handle.grpc_address, "--calls", str(calls)]
    procs = [
        subprocess.Popen(
            [*cmd, "--index", str(k)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        for k in range(clients)
    ]
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("a client worker failed to start")
        t0 = time.time()
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        reports = [json.loads(p.stdout.readline()) for p in procs]
    finally:
        for p in procs:
            p.wait(60)
    elapsed = max(r["end"] for r in reports) - t0
    sizes = [b for r in reports for b in r["batch_sizes"]]
    return {
        "requests_per_s": clients * calls / elapsed,
        "mean_batch": float(np.mean(sizes)),
        "seconds": elapsed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--device", default="cpu")
    ap.add_argument(
        "--model",
        choices=("default", "embedded", "small"),
        default="default",
        help=(
            "default: DefaultPolicyConfig() (H=50, CNN at 128x128); embedded: the architecture "
            "`uqvla serve` ships (CNN at 32x32 after resizing the same 128x128 input); "
            "small: narrow nets, same I/O"
        ),
    )
    ap.add_argument("--reps", type=int, default=30, help="sequential calls per transport")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--calls", type=int, default=25, help="calls per client in the throughput run")
    ap.add_argument("--num-samples", type=int, default=5)
    ap.add_argument("--num-steps", type=int, default=10)
    ap.add_argument("--max-wait-ms", type=float, default=5.0)
    ap.add_argument("--torch-threads", type=int, default=None, help="e.g. 1 on a shared CPU")
    ap.add_argument("--json", help="also write the numbers here")
    ap.add_argument("--client-worker", metavar="ADDRESS", help=argparse.SUPPRESS)
    ap.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client_worker:
        return client_worker(args.client_worker, args.index, args.calls)

    import torch

    from uqvla.ensemble import make_random_ensemble
    from uqvla.policies.default import DefaultPolicyConfig
    from uqvla.server.launch import serve_in_thread
    from uqvla.server.settings import ServerSettings

    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    config = None
    if args.model == "small":  # same wire payload, a fraction of the compute
        config = DefaultPolicyConfig(
            cnn_channels=(8, 16), context_dim=32, hidden_dim=64, num_blocks=1
        )
    if args.model == "embedded":
        from uqvla.defaults import DEFAULT_POLICY_CONFIG

        config = DEFAULT_POLICY_CONFIG
    ensemble = make_random_ensemble(2, config, seed=0)
    ensemble.members = [m.to(args.device) for m in ensemble.members]
    common = dict(
        http_port=0,
        grpc_port=0,
        num_samples=args.num_samples,
        num_steps=args.num_steps,
        max_wait_ms=args.max_wait_ms,
        max_queue=1024,
        torch_threads=args.torch_threads,
        log_json=False,
    )
    results: dict[str, object] = {
        "device": torch.cuda.get_device_name()
        if args.device.startswith("cuda")
        else f"cpu ({torch.get_num_threads()} threads)",
        "config": {
            "model": args.model,
            "members": 2,
            "chunk": [ensemble.spec.chunk_len, ensemble.spec.action_dim],
            "cameras": "2 x 128x128",
            "B": args.num_samples,
            "N_s": args.num_steps,
        },
    }
    settings = ServerSettings(max_batch=16, **common)
    with serve_in_thread(settings, ensemble=ensemble) as h:
        results["latency"] = latency(h, settings, args.reps)
        results["batched"] = throughput(h, args.clients, args.calls)
    with serve_in_thread(ServerSettings(max_batch=1, **common), ensemble=ensemble) as h:
        results["unbatched"] = throughput(h, args.clients, args.calls)
    results["batching_speedup"] = (
        results["batched"]["requests_per_s"] / results["unbatched"]["requests_per_s"]
    )

    lat = results["latency"]
    print(f"device: {results['device']}   config: {results['config']}")
    print("latency, one observation          median ms  ratio     min ms  ratio")
    for name, key, target in (("in-process engine.submit", "in_process", ""),
                              ("gRPC round trip", "grpc", "(target <= 1.3)"),
                              ("HTTP round trip", "http", "(target <= 1.6)")):  # fmt: skip
        med, low = lat[f"{key}_ms"], lat[f"{key}_min_ms"]
        rm, rl = lat.get(f"{key}_ratio", 1.0), lat.get(f"{key}_ratio_min", 1.0)
        print(f"  {name:26s} {med:9.2f}  x{rm:.3f}  {low:9.2f}  x{rl:.3f}  {target}")
    b, u = results["batched"], results["unbatched"]
    print(f"throughput, {args.clients} concurrent gRPC clients x {args.calls} calls")
    print(
        f"  batching on (max_batch=16) {b['requests_per_s']:8.2f} req/s  mean batch {b['mean_batch']:.1f}"
    )
    print(f"  max_batch=1                {u['requests_per_s']:8.2f} req/s")
    print(f"  speedup                    x{results['batching_speedup']:.2f}  (target >= 3)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
