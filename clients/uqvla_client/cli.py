"""uqvla-client: talk to a running service from a shell; every command prints JSON.

    uqvla-client --url grpc://127.0.0.1:50051 health
    uqvla-client info
    uqvla-client act --npz obs.npz --instruction "put the bowl on the plate" --seed 0
    uqvla-client select --pool round1 -n 8 --tau 1.0
    uqvla-client watch --episode ep-7 --max-events 10

The .npz for act is the observation format of uqvla_client.npz. An error prints its JSON on
stdout, one line on stderr, and exits with a status from docs/cli.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from uqvla_client.cli_support import HelpFormatter, add_version
from uqvla_client.exit_codes import ExitCode, fail

# numpy and the transports (grpc, httpx) load when a command runs: --help and --version
# import neither (tests/test_cli.py)

DEFAULT_URL = "http://127.0.0.1:8000"


def _jsonable(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


def _print(value: Any) -> None:
    print(json.dumps(_jsonable(value), indent=2, sort_keys=True), flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uqvla-client", description=__doc__, formatter_class=HelpFormatter
    )
    add_version(parser, "uqvla-client")
    parser.add_argument(
        "--url",
        default=os.environ.get("UQVLA_URL", DEFAULT_URL),
        help="http://, https://, grpc:// or grpcs:// address (env UQVLA_URL)",
    )
    parser.add_argument(
        "--token", default=os.environ.get("UQVLA_TOKEN"), help="bearer token (env UQVLA_TOKEN)"
    )
    parser.add_argument("--timeout", type=float, default=30.0, help="per-call deadline, seconds")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, helptext: str) -> argparse.ArgumentParser:
        return sub.add_parser(
            name, help=helptext, description=helptext, formatter_class=HelpFormatter
        )

    command("health", "is the server ready? (exit 1 if not)")
    command("info", "model info: version, members, chunk shape, cameras")

    act = command("act", "one action chunk + VFD for an observation in an .npz")
    act.add_argument("--npz", required=True, help="observation file (uqvla_client.npz format)")
    act.add_argument("--instruction", default=None, help="language instruction (none = the .npz's)")
    act.add_argument("--seed", type=int, default=None, help="sampling seed (none = random)")
    act.add_argument("--estimators", default="", help="comma-separated baselines, e.g. action_l2")
    act.add_argument(
        "--num-samples", type=int, default=None, help="noise samples B (none = the server's)"
    )
    act.add_argument(
        "--num-steps", type=int, default=None, help="Euler steps N_s (none = the server's)"
    )

    select = command("select", "SAVE selection over a registered pool")
    select.add_argument("--pool", required=True, help="pool id")
    select.add_argument("-n", type=int, required=True, help="how many queries to select")
    select.add_argument("--tau", type=float, default=1.0, help="selection temperature")
    select.add_argument("--seed", type=int, default=0, help="selection seed")
    select.add_argument(
        "--strategy",
        default="save",
        help="selection strategy (the server's OpenAPI document lists them)",
    )
    select.add_argument("--estimator", default="vfd", help="score the strategy ranks by")
    select.add_argument(
        "--exclude-previous", action="store_true", help="skip candidates selected before"
    )
    select.add_argument("--no-commit", action="store_true", help="do not store the batch")

    watch = command("watch", "follow live score events (one JSON object per line)")
    watch.add_argument("--episode", default="", help="only this episode (empty = all)")
    watch.add_argument("--task", default="", help="only this task (empty = all)")
    watch.add_argument(
        "--max-events", type=int, default=None, help="stop after this many (none = no limit)"
    )
    watch.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        help="stop after this many quiet seconds (none = never)",
    )
    return parser


def _run(args: argparse.Namespace) -> int:
    from uqvla_client.connect import connect
    from uqvla_client.npz import load_npz_observation

    with connect(args.url, token=args.token, timeout=args.timeout) as client:
        if args.command == "health":
            ok = client.health()
            _print({"ok": ok, "url": args.url})
            return 0 if ok else 1
        if args.command == "info":
            _print(client.model_info())
        elif args.command == "act":
            obs = load_npz_observation(args.npz, args.instruction)
            estimators = [e for e in args.estimators.split(",") if e]
            result = client.act(
                obs,
                seed=args.seed,
                estimators=estimators,
                num_samples=args.num_samples,
                num_steps=args.num_steps,
            )
            _print(asdict(result))
        elif args.command == "select":
            _print(
                client.select_queries(
                    args.pool,
                    args.n,
                    tau=args.tau,
                    seed=args.seed,
                    strategy=args.strategy,
                    estimator=args.estimator,
                    exclude_previous=args.exclude_previous,
                    commit=not args.no_commit,
                )
            )
        elif args.command == "watch":
            events = client.watch(args.episode, args.task, timeout=args.idle_timeout)
            for count, event in enumerate(events, start=1):
                print(json.dumps(_jsonable(event), sort_keys=True), flush=True)
                if args.max_events is not None and count >= args.max_events:
                    events.close()
                    break
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from uqvla_client.errors import ServiceError

    try:
        return _run(args)
    except ServiceError as err:
        _print({"error": {"code": err.code, "field": err.field, "message": err.message}})
        where = f" ({err.field})" if err.field else ""
        if err.code == "UNAVAILABLE":
            return fail("uqvla-client", f"{args.url}: {err.message}", ExitCode.UNREACHABLE)
        return fail("uqvla-client", f"{err.code}{where}: {err.message}", ExitCode.SERVICE_ERROR)
    except (ValueError, OSError) as err:
        _print({"error": {"code": "INVALID_ARGUMENT", "field": "", "message": str(err)}})
        return fail("uqvla-client", str(err), ExitCode.BAD_CONFIG)


if __name__ == "__main__":
    sys.exit(main())
