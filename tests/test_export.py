"""ONNX export: onnxruntime runs an exported policy as the project does (the same joint targets for
the same observation and noise, to 1e-5), its metadata is the contract, a file made for another
robot is refused, and an exported policy walks the episodes of the original in MuJoCo."""

import json

import numpy as np
import onnx
import pytest
import torch

from biro_model.contract import OBS_DIM
from biro_model.errors import ConfigError
from biro_model.onnx_file import file_digest, read_metadata
from biro_model.robot_config import RobotConfig
from diffusion import checkpoint
from diffusion.config import DiffusionConfig
from diffusion.model import DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.policy import DiffusionController
from diffusion.samplers import ddim_sample, ddpm_sample
from diffusion.schedule import make_schedule
from eval.cli import main
from eval.controllers import DEFAULTS, parse_controller
from eval.evaluate import EvalConfig, run_cell
from eval.export import export_policy
from eval.onnx_controller import ONNXController, session
from rl_teacher.policy import RLController

ROBOT = RobotConfig()


def _observations(n: int, seed: int = 0) -> np.ndarray:
    """Contract observations near the data's (the checkpoint's normaliser, inverted)."""
    _, _, normalizer, _, _ = checkpoint.load(DEFAULTS["diffusion"])
    z = np.random.default_rng(seed).normal(size=(n, OBS_DIM))
    return (z * normalizer.obs_std + normalizer.obs_mean).astype(np.float32)


def _project_targets(path, obs: np.ndarray, noise: np.ndarray, sampler: str, steps: int, deterministic=False):
    """The project's reference sampler (PyTorch), its normaliser and the joint-range clip."""
    _, net, normalizer, _, _ = checkpoint.load(path)
    schedule = make_schedule(net.config)
    x = normalizer.obs(torch.as_tensor(obs))
    if sampler == "ddpm":
        action = ddpm_sample(net, schedule, x, noise=torch.as_tensor(noise), deterministic=deterministic)
    else:
        action = ddim_sample(net, schedule, x, steps=steps, noise=torch.as_tensor(noise))
    targets = normalizer.unaction(action.double()).numpy().reshape(len(obs), net.config.horizon, 6)
    return np.clip(targets, ROBOT.joint_lower, ROBOT.joint_upper)


@pytest.mark.parametrize(
    "options, sampler, steps, deterministic",
    [("", "ddpm", 60, False), ("?sampler=ddim&steps=10", "ddim", 10, False), ("?deterministic=1", "ddpm", 60, True)],
)
def test_onnxruntime_samples_as_the_project_does(tmp_path, options, sampler, steps, deterministic):
    out = tmp_path / "policy.onnx"
    meta = export_policy(f"diffusion{options}", out)
    assert meta["policy"]["noise_shape"] == [steps + 1, "robots", 6]
    obs = _observations(7)
    noise = np.random.default_rng(1).normal(size=(steps + 1, 7, 6)).astype(np.float32)
    ours = _project_targets(DEFAULTS["diffusion"], obs, noise, sampler, steps, deterministic)
    theirs = session(out).run(None, {"observation": obs, "noise": noise})[0]
    assert theirs.shape == (7, 1, 6)
    assert np.abs(theirs - ours).max() < 1e-5


def test_the_teacher_and_the_baseline_export_as_they_act(tmp_path):
    obs = _observations(5, seed=2)
    export_policy("rl", tmp_path / "rl.onnx")
    export_policy("bc", tmp_path / "bc.onnx")
    rl = session(tmp_path / "rl.onnx").run(None, {"observation": obs})[0][:, 0]
    assert np.abs(rl - RLController(DEFAULTS["rl"]).act(obs.astype(float))).max() < 1e-5
    bc = session(tmp_path / "bc.onnx").run(None, {"observation": obs})[0][:, 0]
    reference = DiffusionController(str(DEFAULTS["bc"]), joint_lower=ROBOT.joint_lower, joint_upper=ROBOT.joint_upper)
    assert np.abs(bc - reference.act(obs.astype(float))).max() < 1e-5


def test_the_metadata_is_the_contract(tmp_path):
    out = tmp_path / "policy.onnx"
    export_policy("diffusion?sampler=ddim&steps=10", out)
    props = {p.key: json.loads(p.value) for p in onnx.load(str(out)).metadata_props}
    # what a robot-side program reads, one key each
    assert props["robot.joint_names"] == list(ROBOT.joint_names)
    assert props["robot.default_joint_pos"] == list(ROBOT.default_joint_pos)
    assert props["robot.kp"] == list(ROBOT.kp) and props["robot.kd"] == list(ROBOT.kd)
    assert props["control_hz"] == 50.0 and props["history"] == 5 and len(props["state_layout"]) == 7
    assert props["policy.sampler"] == "ddim" and props["policy.sampler_steps"] == 10
    assert props["policy.checkpoint_sha256"] == file_digest(DEFAULTS["diffusion"])
    assert props["policy.checkpoint"] == "checkpoints/diffusion_merged/policy.pt"
    assert read_metadata(out)["robot"]["joint_names"] == list(ROBOT.joint_names)


def test_a_file_for_another_robot_or_no_export_is_refused(tmp_path):
    out = tmp_path / "policy.onnx"
    export_policy("rl", out)
    model = onnx.load(str(out))
    for prop in model.metadata_props:
        if prop.key == "robot.joint_names":
            names = json.loads(prop.value)
            prop.value = json.dumps(names[3:] + names[:3])  # the legs swapped
    onnx.save(model, str(tmp_path / "swapped.onnx"))
    with pytest.raises(ConfigError, match=r"robot\.joint_names is"):
        ONNXController(tmp_path / "swapped.onnx")
    del model.metadata_props[:]
    onnx.save(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(ConfigError, match="without this project's metadata"):
        parse_controller(f"onnx:{tmp_path / 'bare.onnx'}")
    (tmp_path / "text.onnx").write_text("not a model")
    with pytest.raises(ConfigError, match="not an ONNX file"):
        parse_controller(f"onnx:{tmp_path / 'text.onnx'}")


def test_a_chunked_export_runs_receding_horizon_as_the_policy(tmp_path):
    cfg = DiffusionConfig(latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16)
    cfg = DiffusionConfig(**{**cfg.__dict__, "horizon": 4, "execute": 2})
    torch.manual_seed(0)
    net = DiffusionNet(cfg)
    rng = np.random.default_rng(0)
    normalizer = Normalizer.fit(rng.normal(size=(100, OBS_DIM)), rng.uniform(-0.5, 0.5, size=(100, 24)))
    path = checkpoint.save(tmp_path / "chunks.pt", "diffusion", cfg, net, normalizer, {})
    export_policy(f"diffusion:{path}?sampler=ddim&steps=4", tmp_path / "chunks.onnx")
    ours = DiffusionController(str(path), sampler="ddim", steps=4, seed=3, joint_lower=ROBOT.joint_lower,
                               joint_upper=ROBOT.joint_upper)  # fmt: skip
    theirs = ONNXController(tmp_path / "chunks.onnx", seed=3)
    obs = _observations(3, seed=4).astype(float)
    for step in range(5):
        if step == 3:
            ours.reset(np.array([1]))
            theirs.reset(np.array([1]))
        assert np.abs(ours.act(obs) - theirs.act(obs)).max() < 1e-5


def test_zero_noise_is_one_action_per_observation_and_exports_as_it_acts(tmp_path):
    """zero_noise=1: every noise of the sampler zero, so the same observations give the same targets
    whatever the seed or call (a noisy draw does not); its export is fed zeros and acts the same."""
    obs = _observations(5).astype(float)
    spec = "diffusion?sampler=ddim&steps=10&zero_noise=1"
    first, second = (parse_controller(spec, seed=s)[1]() for s in (0, 1))
    assert np.array_equal(first.act(obs), first.act(obs)) and np.array_equal(first.act(obs), second.act(obs))
    noisy = parse_controller("diffusion?sampler=ddim&steps=10", seed=0)[1]()
    assert np.abs(noisy.act(obs) - first.act(obs)).max() > 1e-3
    meta = export_policy(spec, tmp_path / "zero.onnx")
    assert meta["policy"]["zero_noise"] and meta["policy"]["deterministic"]
    exported = ONNXController(tmp_path / "zero.onnx", seed=7)
    assert np.abs(exported.act(obs) - first.act(obs)).max() < 1e-5


@pytest.mark.closed_loop
def test_an_exported_policy_walks_the_episodes_of_the_original(tmp_path):
    """Closed loop in MuJoCo, 3 robots for 2 s at 0.3 m/s: the same noise draws, the same episodes
    (float32 differences of ~1e-6 per action; the distances agree to a millimetre)."""
    export_policy("diffusion", tmp_path / "policy.onnx")
    config = EvalConfig(terrains=("flat",), speeds=(0.3,), episodes=3, duration=2.0)
    original = run_cell(parse_controller("diffusion", seed=5)[1](), "flat", 0.3, config)
    exported = run_cell(parse_controller(f"onnx:{tmp_path / 'policy.onnx'}", seed=5)[1](), "flat", 0.3, config)
    for a, b in zip(original, exported, strict=True):
        assert a["survived"] and b["survived"]
        assert a["distance_m"] > 0.2  # it walks
        assert abs(a["distance_m"] - b["distance_m"]) < 1e-3


def test_the_export_command(tmp_path, capsys):
    out = tmp_path / "rl.onnx"
    assert main(["export", "--controller", "rl", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["kind"] == "rl" and summary["checkpoint_sha256"] == file_digest(DEFAULTS["rl"])
    assert main(["export", "--controller", "rl", "-o", str(out)]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    assert main(["export", "--controller", "mpc", "-o", str(tmp_path / "m.onnx")]) == 2
    assert "no network to export" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def test_bench_sampler_measures_onnxruntime_beside_the_fast_path(capsys):
    assert main(["bench", "sampler", "--seconds", "0.05", "--net", "latent_dim=128", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["onnxruntime_ddpm60_ms"] > 0 and result["onnxruntime_ddim10_ms"] > 0 and result["fast_ms"] > 0
    assert result["onnxruntime_max_abs_diff"] < 1e-5
    # --net: a single-step network of those sizes, its share over the paper-size policy of the same run
    assert result["net"] == {"latent_dim": 128}
    for sampler in ("ddpm60", "ddim10", "ddim10_eta1", "ddim20_eta1"):
        assert result[f"net_{sampler}_share"] == pytest.approx(
            result[f"net_{sampler}_ms_per_control_step"] / result["chunk_h1_k1_ddpm60_ms_per_control_step"]
        )
        # and its chunks, each over that network's own single-step DDPM-60 policy
        for h, k in ((4, 1), (4, 2), (8, 4), (16, 8)):
            chunk = result[f"net_chunk_h{h}_k{k}_{sampler}_ms_per_control_step"]
            assert result[f"net_chunk_h{h}_k{k}_{sampler}_net_share"] == pytest.approx(
                chunk / result["net_ddpm60_ms_per_control_step"]
            )


def test_bench_sampler_refuses_a_bad_network_size_before_timing(capsys):
    assert main(["bench", "sampler", "--net", "latent_dim=0"]) == 2
    assert "DiffusionConfig.latent_dim: expected >= 1, found 0" in capsys.readouterr().err
