"""Benchmarks of the learned parts: ``bench sampler``, ``bench train``, ``bench rl``.

Each measures a baseline in the same run (eager reference, dense matmul peak, parts of PPO).
Single-core numbers pin torch and numba to one thread.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from diffusion.config import DiffusionConfig


def _timeit(fn, seconds: float = 1.0, min_runs: int = 5) -> float:
    """Median seconds per call over repeated runs."""
    fn()
    times: list[float] = []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or len(times) < min_runs:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_sampler(seconds: float = 2.0, seed: int = 0, sizes: dict[str, int] | None = None) -> dict:
    """The diffusion policy's sampling cost at the paper's sizes (reference, fast path, ONNX, chunks);
    with ``sizes`` (``--net``) also a network of those sizes, single-step and chunked, beside them."""
    from diffusion.config import DiffusionConfig
    from diffusion.fast_sampler import FastSampler
    from diffusion.model import DiffusionNet
    from diffusion.samplers import ddpm_sample
    from diffusion.schedule import make_schedule

    other = DiffusionConfig(**sizes) if sizes else None  # a size out of range is refused before any timing
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(seed)
        cfg = DiffusionConfig()
        net, schedule = DiffusionNet(cfg).eval(), make_schedule(cfg)
        obs, noise = torch.randn(1, cfg.obs_dim), torch.randn(cfg.steps + 1, 1, cfg.action_dim)
        fast, ddim = FastSampler(net, schedule), FastSampler(net, schedule, ddim_steps=10)
        reference_s = _timeit(lambda: ddpm_sample(net, schedule, obs, noise=noise), seconds)
        fast_s = _timeit(lambda: fast.sample(obs[0].numpy(), noise[:, 0].numpy()), seconds)
        ddim_s = _timeit(lambda: ddim.sample(obs[0].numpy(), noise[:11, 0].numpy()), seconds)
        # An evaluation cell's robots (10) through the fast path: the hidden layers share weight loads.
        cell_obs = torch.randn(10, cfg.obs_dim).numpy()
        cell_noise = torch.randn(cfg.steps + 1, 10, cfg.action_dim).numpy()
        cell_s = _timeit(lambda: fast.sample_batch(cell_obs, cell_noise), seconds)
        ref = ddpm_sample(net, schedule, obs, noise=noise)[0].numpy()
        diff = float(np.abs(fast.sample(obs[0].numpy(), noise[:, 0].numpy()) - ref).max())
        chunks = _chunk_costs(obs[0].numpy(), seconds / 4, seed, other)
        onnx = _onnx_costs(net, obs, noise, seconds)
        torch.set_num_threads(threads)
        batch = torch.randn(256, cfg.obs_dim)
        batch_noise = torch.randn(cfg.steps + 1, 256, cfg.action_dim)
        batch_s = _timeit(lambda: ddpm_sample(net, schedule, batch, noise=batch_noise), seconds, 3)
    finally:
        torch.set_num_threads(threads)
    return {
        "reference_ms": reference_s * 1e3,
        "fast_ms": fast_s * 1e3,
        "speedup": reference_s / fast_s,
        "max_abs_diff": diff,
        "ddim10_ms": ddim_s * 1e3,
        "fast_batch10_ms_per_action": cell_s / 10 * 1e3,
        "batch256_actions_per_s": 256 / batch_s,
        "control_hz_possible": 1.0 / fast_s,
        **chunks,
        **({"net": dict(sizes)} if sizes else {}),
        **onnx,
        "target_speedup": 15.0,
        "target_met": bool(reference_s / fast_s >= 15.0 and diff <= 1e-4),
    }


CHUNKS = ((4, 1), (4, 2), (8, 4), (16, 8))  # (horizon H, execute k) of issue 19's study


def _chunk_costs(obs: np.ndarray, seconds: float, seed: int, other: DiffusionConfig | None = None) -> dict[str, float]:
    """Fast-path cost per control step of chunked policies at batch 1 on one core: one sample of
    H actions serves k control steps, so the cost per step is the sample's time / k. DDPM-60,
    DDIM-10, and DDIM-10 and -20 at eta 1 each, and the single-step policy (H = k = 1) of the same
    run as the baseline: each variant's ``share`` is its cost over the single-step DDPM-60 policy's
    (issue 19's goal: at most 0.25). With ``other`` (a DiffusionConfig of ``--net`` sizes), that
    single-step network too (keys ``net_<sampler>_...``) and its chunks (``net_chunk_hH_kK_...``), whose
    ``net_share`` is over that network's single-step DDPM-60 cost."""
    from dataclasses import replace

    from diffusion.config import DiffusionConfig
    from diffusion.fast_sampler import FastSampler
    from diffusion.model import DiffusionNet
    from diffusion.schedule import make_schedule

    variants = [(f"chunk_h{h}_k{k}", DiffusionConfig(horizon=h, execute=k)) for h, k in ((1, 1), *CHUNKS)]
    if other is not None:
        variants.append(("net", other))
        variants += [(f"net_chunk_h{h}_k{k}", replace(other, horizon=h, execute=k)) for h, k in CHUNKS]
    out: dict[str, float] = {}
    for label, cfg in variants:
        torch.manual_seed(seed)
        model, schedule = DiffusionNet(cfg).eval(), make_schedule(cfg)
        for name, ddim, eta in (
            ("ddpm60", None, 0.0),
            ("ddim10", 10, 0.0),
            ("ddim10_eta1", 10, 1.0),
            ("ddim20_eta1", 20, 1.0),
        ):
            fast = FastSampler(model, schedule, ddim_steps=ddim, eta=eta)
            noise = torch.randn((ddim or cfg.steps) + 1, cfg.chunk_dim).numpy()
            per_sample = _timeit(lambda fast=fast, noise=noise: fast.sample(obs, noise), seconds)
            out[f"{label}_{name}_ms_per_control_step"] = per_sample / cfg.execute * 1e3
    single = out["chunk_h1_k1_ddpm60_ms_per_control_step"]
    for key in [k for k in out if k != "chunk_h1_k1_ddpm60_ms_per_control_step"]:
        out[key.replace("_ms_per_control_step", "_share")] = out[key] / single
    if other is not None:  # the wider network's chunks against its own single-step policy
        single_net = out["net_ddpm60_ms_per_control_step"]
        for key in [k for k in out if k.startswith("net_chunk") and k.endswith("_ms_per_control_step")]:
            out[key.replace("_ms_per_control_step", "_net_share")] = out[key] / single_net
    return out


def _onnx_costs(net, obs: torch.Tensor, noise: torch.Tensor, seconds: float) -> dict[str, float]:
    """onnxruntime (one intra-op thread) on the exported sampling graph of the same network, batch 1:
    DDPM-60 and DDIM-10 per action, and its largest difference from the reference sampler."""
    import dataclasses
    import tempfile
    from pathlib import Path

    from biro_model.onnx_file import export_module
    from biro_model.robot_config import RobotConfig
    from diffusion.export import SamplerGraph
    from diffusion.normalizer import Normalizer
    from diffusion.samplers import ddpm_sample
    from diffusion.schedule import make_schedule
    from eval.onnx_controller import session

    cfg = net.config
    a = cfg.chunk_dim
    identity = Normalizer(np.zeros(cfg.obs_dim), np.ones(cfg.obs_dim), -np.ones(a), np.ones(a))
    # joint ranges wide enough that the clip is inactive on these normalised actions
    wide = dataclasses.replace(RobotConfig(), joint_lower=(-10.0,) * 6, joint_upper=(10.0,) * 6)
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, ddim in (("ddpm60", None), ("ddim10", 10)):
            file = Path(folder) / f"{name}.onnx"
            draws = noise[: (ddim or cfg.steps) + 1]
            export_module(SamplerGraph(net, identity, wide, ddim), (obs, draws), file, {"kind": "diffusion"})
            run = session(file)
            feed = {"observation": obs.numpy(), "noise": draws.numpy()}
            out[f"onnxruntime_{name}_ms"] = _timeit(lambda run=run, feed=feed: run.run(None, feed), seconds) * 1e3
            if ddim is None:
                ref = ddpm_sample(net, make_schedule(cfg), obs, noise=noise).numpy()
                out["onnxruntime_max_abs_diff"] = float(np.abs(run.run(None, feed)[0].reshape(ref.shape) - ref).max())
    return out


def bench_train(seconds: float = 5.0, seed: int = 0, epochs: int = 6, device: str = "cpu") -> dict:
    """Training samples/s at batch 4000, fp32 and bf16 autocast side by side, the fraction of this
    device's dense-matmul FLOP rate, and the final validation loss of a short training in each."""
    from biro_model.devices import autocast, cpu_has_bf16, resolve_device
    from diffusion.config import DiffusionConfig
    from diffusion.model import DiffusionNet
    from diffusion.objective import NoiseLoss
    from diffusion.train import keep_freed_memory, make_optimizer

    where = resolve_device(device)
    sync = torch.cuda.synchronize if where.type == "cuda" else (lambda: None)
    torch.manual_seed(seed)
    keep_freed_memory()  # as training does
    cfg, batch = DiffusionConfig(), 4000
    loss_fn = NoiseLoss(cfg)
    obs, act = torch.randn(batch, cfg.obs_dim), torch.rand(batch, cfg.action_dim) * 2 - 1
    obs, act = obs.to(where), act.to(where)
    bf16 = where.type == "cuda" or cpu_has_bf16()

    def stepper(precision: str):
        torch.manual_seed(seed)
        net = DiffusionNet(cfg).to(where)
        optimizer = make_optimizer(net, 1e-4)

        def step():
            with autocast(precision, where):
                loss = loss_fn(net, obs, act)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            sync()

        return net, step

    net, step = stepper("fp32")
    _, step_bf16 = stepper("bf16")
    n = 1024
    a, b = torch.randn(n, n, device=where), torch.randn(n, n, device=where)
    # Interleaved: an fp32 step, a bf16 step, then the matmul baseline, again and again, so that a
    # slower stretch of a shared machine slows every side of the ratios alike.
    step(), a @ b
    if bf16:
        step_bf16()
    step_times: list[float] = []
    bf16_times: list[float] = []
    matmul_times: list[float] = []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or len(step_times) < 5:
        t0 = time.perf_counter()
        step()
        t1 = time.perf_counter()
        if bf16:
            step_bf16()
        t2 = time.perf_counter()
        for _ in range(4):
            a @ b
        sync()
        step_times.append(t1 - t0)
        bf16_times.append(t2 - t1)
        matmul_times.append((time.perf_counter() - t2) / 4)
    step_s, matmul_s = float(np.median(step_times)), float(np.median(matmul_times))
    params = sum(p.numel() for n, p in net.named_parameters() if n.endswith("weight"))
    model_flops = 6 * params * batch  # forward 2 + backward 4 FLOPs per weight and sample
    matmul_gflops = 2 * n**3 / matmul_s / 1e9
    model_gflops = model_flops / step_s / 1e9
    out = {
        "samples_per_s": batch / step_s,
        "model_gflops": model_gflops,
        "matmul_gflops": matmul_gflops,
        "fraction": model_gflops / matmul_gflops,
        "threads": torch.get_num_threads(),
        "device": str(where),
        "target_fraction": 0.6,
        "target_met": bool(model_gflops / matmul_gflops >= 0.6),
        "bf16_available": bf16,
    }
    if bf16:
        out |= _bf16_comparison(batch / float(np.median(bf16_times)), batch / step_s, seed, epochs, str(where))
    return out


def _bf16_comparison(bf16_rate: float, fp32_rate: float, seed: int, epochs: int, device: str = "cpu") -> dict:
    """A short training in each precision on the same synthetic demos: the final validation MSE."""
    import tempfile
    from pathlib import Path

    from biro_model.data.synthetic import synthetic_dataset
    from diffusion.config import TrainConfig
    from diffusion.train import train

    losses = {}
    with tempfile.TemporaryDirectory() as folder:
        data = synthetic_dataset(Path(folder) / "demos.h5", 60_000, "rl", seed, episode_steps=300)
        for precision in ("fp32", "bf16"):
            config = TrainConfig(
                epochs=epochs,
                batch_size=500,
                lr_warmup_steps=20,
                seed=seed,
                save_every=epochs,
                precision=precision,
                device=device,
            )
            result = train(data, Path(folder) / precision, config, progress=False)
            losses[precision] = result["final_val_mse"]
    ratio = losses["bf16"] / losses["fp32"]
    speedup = bf16_rate / fp32_rate
    return {
        "bf16_samples_per_s": bf16_rate,
        "bf16_speedup": speedup,
        "fp32_final_val_mse": losses["fp32"],
        "bf16_final_val_mse": losses["bf16"],
        "bf16_val_mse_ratio": ratio,
        "bf16_epochs": epochs,
        "bf16_target_speedup": 1.5,
        "bf16_target_met": bool(speedup >= 1.5 and abs(ratio - 1) <= 0.05),
    }


def bench_rl(iterations: int = 3, num_envs: int = 1024, seed: int = 0) -> dict:
    """PPO samples/s: env stepping (with the policy's inference), the update, and both together."""
    from rl_teacher.config import PPOConfig, RLEnvConfig
    from rl_teacher.train import TrainConfig, build_algorithm, collect_rollout
    from rl_teacher.vec_env import BoltVecEnv

    torch.manual_seed(seed)
    env = BoltVecEnv(RLEnvConfig(num_envs=num_envs), seed=seed)
    env.set_randomisation_strength(1.0)  # the training's cost once the randomisation is in full
    ppo = PPOConfig()
    alg = build_algorithm(env, ppo)
    alg.train_mode()
    obs = env.get_observations()
    collect, update = [], []
    for _ in range(iterations):
        t0 = time.perf_counter()
        obs, _, _ = collect_rollout(alg, env, obs, ppo.num_steps_per_env)
        t1 = time.perf_counter()
        alg.update()
        update.append(time.perf_counter() - t1)
        collect.append(t1 - t0)
    samples = ppo.num_steps_per_env * env.num_envs
    c, u = float(np.median(collect)), float(np.median(update))
    return {
        "num_envs": env.num_envs,
        "samples_per_iteration": samples,
        "env_samples_per_s": samples / c,
        "update_samples_per_s": samples / u,
        "total_samples_per_s": samples / (c + u),
        "iteration_s": c + u,
        # make teacher's iterations at this rate, against its 45 min target
        "projected_teacher_min": (c + u) * TrainConfig().iterations / 60,
        "target_teacher_min": 45.0,
        "target_met": bool((c + u) * TrainConfig().iterations / 60 <= 45.0),
    }


def bench_mpc(seconds: float = 10.0, seed: int = 0, terrain: str = "flat", speed: float = 0.5) -> dict:
    """Compute per control step of the optimal-control teacher on one core, walking in MuJoCo."""
    from eval.evaluate import EvalConfig, run_cell
    from mpc_teacher.controller import MPCController

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        controller = MPCController()
        episodes = run_cell(controller, terrain, speed, EvalConfig(episodes=1, duration=seconds, seed=seed))
    finally:
        torch.set_num_threads(threads)
    stats = controller.statistics()
    return {
        "terrain": terrain,
        "speed": speed,
        "steps": stats["step_qp_solves"],
        "step_ms_median": stats["step_ms_median"],
        "step_ms_p99": stats["step_ms_p99"],
        "solve_ms_median": stats["solve_ms_median"],
        "failed_solves": stats["step_qp_failures"] + stats["wbc_qp_failures"],
        "survived": episodes[0]["survived"],
        "budget_ms": 20.0,
        "target_median_ms": 5.0,
        "target_p99_ms": 20.0,
        "target_met": bool(stats["step_ms_median"] <= 5.0 and stats["step_ms_p99"] <= 20.0),
    }
