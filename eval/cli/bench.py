"""Benchmarks: bench."""

from __future__ import annotations

import argparse

from biro_model.atomic import json_text
from eval.cli.common import add_network_option


def _bench(args) -> int:
    """Each bench measures in one run and judges its own target (``target_met``)."""
    if args.what == "env":
        from eval.bench_env import bench_env

        result = bench_env(num_envs=args.envs or 256, seconds=args.seconds, seed=args.seed)
    elif args.what == "data":
        from eval.bench_data import bench_data

        result = bench_data(steps=args.steps, seed=args.seed)
    elif args.what == "sampler":
        from diffusion.config import parse_network
        from eval.bench_models import bench_sampler

        result = bench_sampler(seconds=args.seconds, seed=args.seed, sizes=parse_network(args.net))
    elif args.what == "train":
        from eval.bench_models import bench_train

        result = bench_train(seconds=args.seconds, seed=args.seed, device=args.device)
    elif args.what == "eval":
        from eval.bench_eval import bench_eval

        result = bench_eval(workers=args.workers, seed=args.seed, ray=args.ray or "local")
    elif args.what == "mpc":
        from eval.bench_models import bench_mpc

        result = bench_mpc(seconds=max(args.seconds, 5.0), seed=args.seed)
    else:
        from eval.bench_models import bench_rl

        result = bench_rl(num_envs=args.envs or 1024, seed=args.seed)
    if args.json:
        print(json_text(result, indent=2))
    else:
        for key, value in result.items():
            for name, item in value.items() if isinstance(value, dict) else [("", value)]:
                label = f"{key}.{name}" if name else key
                print(f"{label:48s} {item:,.3f}" if isinstance(item, float) else f"{label:48s} {item}")
        print("target met" if result["target_met"] else "TARGET MISSED")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    p.add_argument("what", choices=["env", "data", "sampler", "train", "rl", "mpc", "eval"], help="what to measure")
    p.add_argument("--steps", type=int, default=500_000, help="bench data: total steps of the pair")
    p.add_argument("--envs", type=int, default=None, help="robots (env: 256, rl: 1024)")
    p.add_argument("--seconds", type=float, default=3.0, help="measuring time per timed part, s")
    p.add_argument("--workers", type=int, default=2, help="bench eval: local processes and Ray CPUs")
    p.add_argument("--ray", metavar="ADDRESS", help="bench eval: a Ray cluster (default: a local instance)")
    p.add_argument("--device", default="cpu", help="bench train: cpu, cuda or auto")
    add_network_option(p, "bench sampler: also a network of these sizes, single-step and chunked (net_chunk_* keys)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_bench)
