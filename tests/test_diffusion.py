from dataclasses import replace

import numpy as np
import pytest
import torch
from numba import njit

from biro_model.data.synthetic import synthetic_dataset
from diffusion import checkpoint
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.fast_sampler import FastSampler
from diffusion.model import BCNet, DiffusionNet
from diffusion.normalizer import Normalizer
from diffusion.objective import NoiseLoss
from diffusion.samplers import ddim_sample, ddpm_sample
from diffusion.schedule import make_schedule
from diffusion.simd_dense import TILE, VEC, aligned, dense, dense_gelu, dense_gelu_batch
from diffusion.train import train

SMALL = DiffusionConfig(
    obs_dim=4,
    action_dim=1,
    latent_hidden=16,
    latent_dim=8,
    denoiser_hidden=64,
    denoiser_layers=3,
    time_embedding=16,
    steps=30,
)
# The contract's sizes (150 -> 6) with small networks: fast to train in a test.
SMALL_CONTRACT = DiffusionConfig(
    latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16
)


def test_terminal_alpha_bar_is_near_zero_and_the_paper_schedule_is_not():
    assert make_schedule(DiffusionConfig()).alpha_bar[-1] == pytest.approx(1.1e-5, rel=0.01)
    paper = make_schedule(DiffusionConfig(beta_scale_to=0))
    assert paper.alpha_bar[-1] == pytest.approx(0.545, abs=0.01)  # the trap the field notes describe


def test_posterior_matches_the_closed_form():
    s = make_schedule(DiffusionConfig())
    rng = np.random.default_rng(0)
    for t in [1, 10, 59]:
        x0, xt = rng.normal(size=6), rng.normal(size=6)
        # Gaussian product: q(x_{t-1}|x_t, x0) ∝ q(x_t|x_{t-1}) q(x_{t-1}|x0)
        a_t, ab_prev = s.alphas[t], s.alpha_bar[t - 1]
        precision = a_t / s.betas[t] + 1 / (1 - ab_prev)
        mean = (np.sqrt(a_t) * xt / s.betas[t] + np.sqrt(ab_prev) * x0 / (1 - ab_prev)) / precision
        np.testing.assert_allclose(s.posterior_c0[t] * x0 + s.posterior_ct[t] * xt, mean, rtol=1e-10)
        assert s.posterior_var[t] == pytest.approx(1 / precision, rel=1e-10)


def test_schedule_against_diffusers_when_installed():
    diffusers = pytest.importorskip("diffusers")
    cfg = DiffusionConfig()
    s = make_schedule(cfg)
    scale = cfg.beta_scale_to / cfg.steps
    ref = diffusers.DDPMScheduler(
        num_train_timesteps=cfg.steps,
        beta_start=cfg.beta_start * scale,
        beta_end=cfg.beta_end * scale,
        beta_schedule="linear",
    )
    np.testing.assert_allclose(s.alpha_bar, ref.alphas_cumprod.numpy(), rtol=1e-5)


@pytest.mark.parametrize("sampler", ["ddpm", "ddim4", "ddim10", "ddim10_eta1", "ddim10_eta0.5", "ddpm_deterministic"])
def test_fast_path_equals_the_reference(sampler):
    torch.manual_seed(0)
    cfg = DiffusionConfig()
    net, s = DiffusionNet(cfg).eval(), make_schedule(cfg)
    obs = torch.randn(5, 150)
    steps = 60 if sampler.startswith("ddpm") else int(sampler[4:].split("_")[0])
    eta = float(sampler.split("_eta")[1]) if "_eta" in sampler else 0.0
    noise = torch.randn(steps + 1, 5, 6)
    det = sampler.endswith("deterministic")
    if sampler.startswith("ddim"):
        ref = ddim_sample(net, s, obs, steps=steps, eta=eta, noise=noise)
        fast = FastSampler(net, s, ddim_steps=steps, eta=eta)
    else:
        ref = ddpm_sample(net, s, obs, noise=noise, deterministic=det)
        fast = FastSampler(net, s)
    one = fast.sample(obs[0].numpy(), noise[:, 0].numpy(), deterministic=det)
    assert np.abs(one - ref[0].numpy()).max() < 1e-4
    batch = fast.sample_batch(obs.numpy(), noise.numpy(), deterministic=det)  # an evaluation cell's robots
    assert batch.shape == (5, 6) and np.abs(batch - ref.numpy()).max() < 1e-4


def test_ddim_with_eta_1_on_every_step_is_ddpm():
    """Song et al. 2021: DDIM with eta = 1 on the full step sequence is DDPM's ancestral sampler."""
    torch.manual_seed(1)
    cfg = DiffusionConfig()
    net, s = DiffusionNet(cfg).eval(), make_schedule(cfg)
    obs, noise = torch.randn(3, 150), torch.randn(cfg.steps + 1, 3, 6)
    ddpm = ddpm_sample(net, s, obs, noise=noise)
    np.testing.assert_allclose(ddim_sample(net, s, obs, steps=cfg.steps, eta=1.0, noise=noise), ddpm, atol=1e-4)
    assert (ddim_sample(net, s, obs, steps=cfg.steps, eta=0.0, noise=noise) - ddpm).abs().max() > 1e-2


@njit
def _dense_both(w, b, x, out, out_gelu):
    dense(w, b, x, out)
    dense_gelu(w, b, x, out_gelu)


@pytest.mark.parametrize("n_in,n_out", [(6, VEC), (37, VEC * TILE), (256, VEC * TILE + 3 * VEC), (5, 2 * VEC * TILE)])
def test_simd_dense_layer_equals_numpy(n_in, n_out):
    rng = np.random.default_rng(n_in)
    w = aligned(rng.normal(size=(n_in, n_out)) / np.sqrt(n_in))
    b, x = rng.normal(size=n_out).astype(np.float32), rng.normal(size=n_in).astype(np.float32)
    out, out_gelu = np.full(n_out, np.nan, np.float32), np.full(n_out, np.nan, np.float32)
    _dense_both(w, b, x, out, out_gelu)
    ref = x.astype(np.float64) @ w + b
    np.testing.assert_allclose(out, ref, atol=1e-5)
    np.testing.assert_allclose(out_gelu, torch.nn.functional.gelu(torch.as_tensor(ref)).numpy(), atol=1e-5)


@njit
def _dense_batch(w, b, x, out):
    dense_gelu_batch(w, b, x, out)


@pytest.mark.parametrize("robots", [1, 3, 11])  # groups of 8, 2 and 1 robots per weight load
def test_simd_batched_layer_equals_numpy_robot_by_robot(robots):
    rng = np.random.default_rng(robots)
    n_in, n_out = 40, VEC * TILE + VEC
    w = aligned(rng.normal(size=(n_in, n_out)) / np.sqrt(n_in))
    b, x = rng.normal(size=n_out).astype(np.float32), rng.normal(size=(robots, n_in)).astype(np.float32)
    out = np.full((robots, n_out), np.nan, np.float32)
    _dense_batch(w, b, x, out)
    ref = torch.nn.functional.gelu(torch.as_tensor(x.astype(np.float64) @ w + b)).numpy()
    np.testing.assert_allclose(out, ref, atol=1e-5)


def test_simd_dense_refuses_a_strided_matrix():
    w = np.zeros((8, 2 * VEC), np.float32)[:, ::2]
    with pytest.raises(Exception, match="C-contiguous float32"):
        vec = np.zeros(VEC, np.float32)
        _dense_both(w, vec, np.zeros(8, np.float32), vec, vec.copy())


def test_fast_path_pads_a_width_that_is_not_whole_vectors():
    torch.manual_seed(1)
    cfg = DiffusionConfig(denoiser_hidden=VEC + 5, denoiser_layers=3)
    net, s = DiffusionNet(cfg).eval(), make_schedule(cfg)
    obs, noise = torch.randn(1, 150), torch.randn(cfg.steps + 1, 1, 6)
    ref = ddpm_sample(net, s, obs, noise=noise)
    one = FastSampler(net, s).sample(obs[0].numpy(), noise[:, 0].numpy())
    assert np.abs(one - ref[0].numpy()).max() < 1e-4


def test_batched_sampling_is_per_robot():
    torch.manual_seed(0)
    net, s = DiffusionNet(DiffusionConfig()).eval(), make_schedule(DiffusionConfig())
    obs, noise = torch.randn(3, 150), torch.randn(61, 3, 6)
    batch = ddpm_sample(net, s, obs, noise=noise)
    one = ddpm_sample(net, s, obs[1:2], noise=noise[:, 1:2])
    np.testing.assert_allclose(batch[1], one[0], atol=1e-6)


def _bimodal(n=4096, seed=0):
    rng = np.random.default_rng(seed)
    obs = np.tile([0.5, -0.2, 0.1, 0.3], (n, 1)).astype(np.float32)
    actions = rng.choice([-0.8, 0.8], size=(n, 1)).astype(np.float32) + rng.normal(0, 0.03, (n, 1)).astype(np.float32)
    return torch.as_tensor(obs), torch.as_tensor(actions)


def test_diffusion_reproduces_both_modes_where_bc_averages():
    torch.manual_seed(0)
    obs, actions = _bimodal()
    net, bc = DiffusionNet(SMALL), BCNet(SMALL)
    loss_fn = NoiseLoss(SMALL)
    opt, opt_bc = torch.optim.Adam(net.parameters(), 2e-3), torch.optim.Adam(bc.parameters(), 2e-3)
    for _ in range(1500):
        i = torch.randint(0, len(obs), (256,))
        loss = loss_fn(net, obs[i], actions[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        loss_bc = torch.mean((bc(obs[i]) - actions[i]) ** 2)
        opt_bc.zero_grad()
        loss_bc.backward()
        opt_bc.step()
    samples = ddpm_sample(net.eval(), make_schedule(SMALL), obs[:400], generator=torch.Generator().manual_seed(1))
    upper = float((samples > 0.4).float().mean())
    lower = float((samples < -0.4).float().mean())
    assert 0.25 < upper < 0.75 and 0.25 < lower < 0.75 and upper + lower > 0.9
    assert abs(float(bc(obs[:1]))) < 0.3  # the MSE baseline sits between the modes


def test_training_lowers_the_loss_is_seeded_and_round_trips(tmp_path):
    data = synthetic_dataset(tmp_path / "demo.h5", 6000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=3, batch_size=500, lr=1e-3, save_every=1, lr_warmup_steps=1)
    board = tmp_path / "tensorboard"
    first = train(data, tmp_path / "a", cfg, progress=False, tensorboard=board)
    again = train(data, tmp_path / "b", cfg, progress=False)
    kind, net, normalizer, info, _payload = checkpoint.load(tmp_path / "a" / "latest.pt")
    assert kind == "diffusion" and info["epoch"] == 3 and (tmp_path / "a" / "curve.png").exists()
    curve = info["curve"]
    assert curve[-1]["train_mse"] < curve[0]["train_mse"]
    assert first["best_val_mse"] == again["best_val_mse"]  # same seed, same model
    _, net_b, *_ = checkpoint.load(tmp_path / "b" / "latest.pt")
    for a, b in zip(net.state_dict().values(), net_b.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    state = torch.load(tmp_path / "a" / "latest.pt", weights_only=True)  # no code execution
    assert set(state) >= {"model", "normalizer", "config_json", "ema"}
    assert isinstance(normalizer, Normalizer) and normalizer.action_low.shape == (6,)
    resumed = TrainConfig(epochs=4, batch_size=500, lr=1e-3, save_every=1, lr_warmup_steps=1)
    train(data, tmp_path / "a", resumed, resume=str(tmp_path / "a" / "latest.pt"), progress=False, tensorboard=board)
    info = checkpoint.load(tmp_path / "a" / "latest.pt")[3]
    assert info["epoch"] == 4
    # TensorBoard: the curve's numbers per epoch, the resumed run's after the first's
    from tensorboard_events import tensorboard_scalars

    scalars = tensorboard_scalars(board)
    assert [step for step, _ in scalars["train/mse"]] == [1, 2, 3, 4]
    np.testing.assert_allclose([v for _, v in scalars["val/mse"]], [r["val_mse"] for r in info["curve"]], rtol=1e-6)


def test_a_split_seed_gives_every_training_seed_the_same_validation_episodes(tmp_path):
    """TrainConfig.seed seeds the split too; with split_seed two seeds validate on the same episodes
    (comparable losses) and still train differently; left out, the split follows the seed."""
    data = synthetic_dataset(tmp_path / "demo.h5", 6000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=1, batch_size=500, save_every=1, lr_warmup_steps=1)

    def run(name, **fields):
        train(data, tmp_path / name, replace(cfg, **fields), progress=False)
        _, net, _, info, _ = checkpoint.load(tmp_path / name / "latest.pt")
        return info["split"]["val_episodes"], net.state_dict()

    (split_0, net_0), (split_1, net_1) = run("s0", seed=0, split_seed=7), run("s1", seed=1, split_seed=7)
    assert split_0 == split_1 and any(not torch.equal(net_0[k], net_1[k]) for k in net_0)
    own = [run(f"own{s}", seed=s)[0] for s in range(4)]
    assert len({tuple(v) for v in own}) > 1  # no split seed: each seed its own split


def test_teacher_labels_of_noisy_observations_are_what_the_teacher_does_on_them(tmp_path):
    """noise_labels teacher: a teacher-labelled sample trained with observation noise is labelled with
    the teacher's action on the noisy observation (label + T(o + n) - T(o) = T(o + n)); clean labels
    keep the recorded one; in a chunk the response moves the first action only (the others are read
    afresh); a run needs the teacher and records its labels."""
    from biro_model.data.loader import DemoLoader
    from biro_model.errors import ConfigError
    from diffusion.objective import NoiseTeacher, Objective
    from rl_teacher.policy import RLController

    teacher = RLController().act
    data = synthetic_dataset(tmp_path / "demo.h5", 3000, "rl", 0, episode_steps=300)
    obs, _ = DemoLoader(data, "train", 0.2, 0).arrays()
    obs = obs[:256]
    labels = teacher(obs).astype(np.float32)  # the teacher's own labels
    normalizer = Normalizer.fit(obs.astype(np.float64), labels.astype(np.float64))
    cfg = SMALL_CONTRACT
    labelled = Objective("bc", cfg, normalizer, 1.0, teacher=NoiseTeacher(teacher, {}))
    clean = Objective("bc", cfg, normalizer, 1.0)
    noisy_obs, noisy_act = labelled.inputs(obs, labels, torch.Generator().manual_seed(3), augment=True)
    raw_obs = noisy_obs.numpy() * normalizer.obs_std + normalizer.obs_mean
    assert np.abs(raw_obs - obs).max() > 0.1  # the noise is on
    expected = torch.as_tensor(teacher(raw_obs), dtype=torch.float32)
    torch.testing.assert_close(normalizer.unaction(noisy_act), expected, atol=1e-4, rtol=0)
    _, clean_act = clean.inputs(obs, labels, torch.Generator().manual_seed(3), augment=True)
    torch.testing.assert_close(normalizer.unaction(clean_act), torch.as_tensor(labels), atol=1e-5, rtol=0)
    assert not torch.allclose(normalizer.unaction(clean_act), expected, atol=1e-3)  # the noise moves the teacher
    # A chunk of 4: its first action is the teacher's on the noisy observation, the next 3 as recorded.
    chunk_obs, chunk_labels = DemoLoader(data, "train", 0.2, 0, horizon=4).arrays()
    chunk_obs, chunk_labels = chunk_obs[:256], chunk_labels[:256]
    chunk_labels[:, :6] = teacher(chunk_obs)
    chunk_cfg = DiffusionConfig(**{**SMALL_CONTRACT.__dict__, "horizon": 4, "execute": 2})
    chunk_norm = Normalizer.fit(chunk_obs.astype(np.float64), chunk_labels.astype(np.float64))
    chunk_objective = Objective("diffusion", chunk_cfg, chunk_norm, 1.0, teacher=NoiseTeacher(teacher, {}))
    generator = torch.Generator().manual_seed(3)
    noisy_obs, noisy_chunk = chunk_objective.inputs(chunk_obs, chunk_labels, generator, augment=True)
    noisy_chunk = chunk_norm.unaction(noisy_chunk)
    raw_obs = noisy_obs.numpy() * chunk_norm.obs_std + chunk_norm.obs_mean
    expected = torch.as_tensor(teacher(raw_obs), dtype=torch.float32)
    torch.testing.assert_close(noisy_chunk[:, :6], expected, atol=1e-4, rtol=0)
    torch.testing.assert_close(noisy_chunk[:, 6:], torch.as_tensor(chunk_labels[:, 6:]), atol=1e-4, rtol=0)
    assert np.abs(chunk_labels[:, :6] - noisy_chunk[:, :6].numpy()).max() > 1e-2  # the first action moved

    train_cfg = TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0, noise_labels="teacher")
    labeller = NoiseTeacher(teacher, {"name": "rl"})
    with pytest.raises(ConfigError, match="no teacher given"):
        train(data, tmp_path / "none", train_cfg, model_cfg=SMALL_CONTRACT, progress=False)
    with pytest.raises(ConfigError, match="needs obs_noise > 0"):
        TrainConfig(noise_labels="teacher")
    assert not (tmp_path / "none").exists()  # refused before any work
    for name, net in (("run", SMALL_CONTRACT), ("chunk", chunk_cfg)):  # a chunk trains on them too
        train(data, tmp_path / name, train_cfg, model_cfg=net, progress=False, teacher=labeller)
        _, trained, _, info, _ = checkpoint.load(tmp_path / name / "latest.pt")
        assert info["train_config"]["noise_labels"] == "teacher" and info["noise_teacher"] == {"name": "rl"}
        assert trained.config.horizon == net.horizon


def test_per_sample_labellers_answer_each_for_the_labels_they_gave(tmp_path):
    """noise_labels labeller: of two teachers, each sample's noise is labelled by the one whose action
    on the clean observation, clipped to the joint ranges, is its label, with that teacher's response
    as executed (clipped): a teacher's own label becomes clip(T_k(o + n)); a label neither gave (an
    MPC demo's) takes the first teacher's response; the run records both."""
    from dataclasses import replace

    from biro_model.data.loader import DemoLoader
    from biro_model.errors import ConfigError
    from biro_model.robot_config import RobotConfig
    from biro_model.shipped import portable_path, shipped_checkpoint
    from diffusion.objective import NoiseTeacher, Objective, SampleLabellers
    from eval.relabel import sample_labellers
    from rl_teacher.policy import RLController

    robot = RobotConfig()
    lower, upper = np.asarray(robot.joint_lower), np.asarray(robot.joint_upper)
    teachers = [shipped_checkpoint("rl"), shipped_checkpoint("rl_push")]
    first, second = (RLController(t).act for t in teachers)
    data = synthetic_dataset(tmp_path / "demo.h5", 3000, "rl", 0, episode_steps=300)
    obs = DemoLoader(data, "train", 0.2, 0).arrays()[0][:300]
    labels = np.clip(first(obs), lower, upper).astype(np.float32)  # samples 0-99: the first teacher's
    labels[100:200] = np.clip(second(obs[100:200]), lower, upper)  # 100-199: the second's
    labels[200:] = np.random.default_rng(0).uniform(lower, upper, (100, 6))  # 200-299: neither's
    assert np.mean(labels[:200] != np.clip(first(obs), lower, upper)[:200]) > 0.3  # the teachers differ
    labellers = sample_labellers(teachers, data)
    np.testing.assert_array_equal(labellers.joint_lower, lower)  # the dataset's ranges
    owner = labellers.owners(obs, labels)
    np.testing.assert_array_equal(owner, np.repeat([0, 1, 0], 100))

    normalizer = Normalizer.fit(obs.astype(np.float64), labels.astype(np.float64))
    objective = Objective("bc", SMALL_CONTRACT, normalizer, 1.0, teacher=labellers)
    noisy_obs, noisy_act = objective.inputs(obs, labels, torch.Generator().manual_seed(3), augment=True)
    raw = (noisy_obs.numpy() * normalizer.obs_std + normalizer.obs_mean).astype(np.float32)

    def executed(act, x):
        return np.clip(act(x), lower, upper)

    expected = labels.copy()  # each teacher's own labels: what it does on the noisy observation
    expected[:100], expected[100:200] = executed(first, raw[:100]), executed(second, raw[100:200])
    expected[200:] += executed(first, raw[200:]) - executed(first, obs[200:])  # neither's: the first's response
    labelled = normalizer.unaction(noisy_act)
    torch.testing.assert_close(labelled, torch.as_tensor(expected, dtype=torch.float32), atol=1e-4, rtol=0)
    assert np.abs(executed(second, raw) - executed(first, raw))[100:200].max() > 1e-2  # a choice made
    unclipped = labels + first(raw) - first(obs)  # the "teacher" labels: past the joint ranges in places
    assert np.any(unclipped[:100] > upper + 1e-3) or np.any(unclipped[:100] < lower - 1e-3)

    only_first = SampleLabellers((NoiseTeacher(first, {}),), lower, upper)  # one teacher answers for all
    response = executed(first, raw) - executed(first, obs)
    np.testing.assert_allclose(only_first.response(obs, raw, labels), response, atol=1e-6)
    raw_response = replace(labellers, clip_response=False).response(obs, raw, labels)  # unclipped, the same owners
    np.testing.assert_allclose(raw_response[100:200], (second(raw) - second(obs))[100:200], atol=1e-6)
    np.testing.assert_allclose(raw_response[:100], (first(raw) - first(obs))[:100], atol=1e-6)
    train_cfg = TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0, noise_labels="labeller")
    train(data, tmp_path / "run", train_cfg, model_cfg=SMALL_CONTRACT, progress=False, teacher=labellers)
    info = checkpoint.load(tmp_path / "run" / "latest.pt")[3]
    recorded = info["noise_teacher"]["per_sample"]
    assert [r["checkpoint"] for r in recorded] == [portable_path(t) for t in teachers]
    with pytest.raises(ConfigError, match="noise_labels labeller: needs obs_noise > 0"):
        TrainConfig(noise_labels="labeller")


def test_bad_checkpoint_is_a_clear_error(tmp_path):
    from biro_model.errors import ConfigError

    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="not a readable checkpoint"):
        checkpoint.load(bad)


def test_ship_keeps_the_run_time_weights_and_writes_a_manifest(tmp_path):
    import json

    from eval.ship import ship_run

    data = synthetic_dataset(tmp_path / "demo.h5", 3000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=2, batch_size=500, lr=1e-3, save_every=1, lr_warmup_steps=1)
    train(data, tmp_path / "run", cfg, model_cfg=SMALL_CONTRACT, progress=False)
    out = ship_run(tmp_path / "run", tmp_path / "shipped", "birodiff train ...", startup=None)
    shipped = torch.load(out / "policy.pt", weights_only=True)
    assert "optimizer" not in shipped and "ema" not in shipped  # run-time weights only
    _, ema_net, *_ = checkpoint.load(tmp_path / "run" / "best.pt", use_ema=True)
    _, shipped_net, *_ = checkpoint.load(out / "policy.pt")
    for a, b in zip(ema_net.state_dict().values(), shipped_net.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"] == "birodiff train ..." and manifest["epochs"] == 2
    assert manifest["data_digest"] and manifest["best_val_mse"] > 0 and manifest["evaluation"] is None
    assert (out / "curve.png").exists() and not list(out.glob("*.tmp"))
    assert manifest["code_revision"] and len(manifest["weights_digest"]) == 16
    # A measurement belongs to its weights: re-shipping the same run keeps it, other weights drop it.
    manifest["evaluation"] = {"cells": ["measured"]}
    (out / "manifest.json").write_text(json.dumps(manifest))
    ship_run(tmp_path / "run", out, "birodiff train ...", startup=None)
    assert json.loads((out / "manifest.json").read_text())["evaluation"] == {"cells": ["measured"]}
    train(data, tmp_path / "other", TrainConfig(**{**vars(cfg), "seed": 1}), model_cfg=SMALL_CONTRACT, progress=False)
    ship_run(tmp_path / "other", out, "birodiff train ...", startup=None)
    assert json.loads((out / "manifest.json").read_text())["evaluation"] is None


def test_ship_refuses_a_policy_that_falls_at_start_and_writes_nothing(tmp_path):
    from biro_model.errors import ConfigError
    from eval.ship import ship_run
    from eval.startup import StartupCheckConfig

    # Two epochs on synthetic data: a policy that cannot walk, so its robots fall in the physics.
    data = synthetic_dataset(tmp_path / "demo.h5", 3000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=2, batch_size=500, lr=1e-3, save_every=1, lr_warmup_steps=1)
    train(data, tmp_path / "run", cfg, model_cfg=SMALL_CONTRACT, progress=False)
    check = StartupCheckConfig(robots=3, seconds=2.0, speeds=(1.0,))
    with pytest.raises(ConfigError, match=r"not shipped: start-up check .*1 m/s: 3/3 fell"):
        ship_run(tmp_path / "run", tmp_path / "shipped", "birodiff train ...", startup=check)
    assert not (tmp_path / "shipped").exists()
    # Accepting the falls ships it, with the measurement in the manifest.
    out = ship_run(
        tmp_path / "run", tmp_path / "shipped", "x", startup=StartupCheckConfig(**{**vars(check), "max_falls": 3})
    )
    import json

    recorded = json.loads((out / "manifest.json").read_text())["startup_check"]
    assert recorded["passed"] and recorded["speeds"][0]["falls"] == 3


@pytest.mark.closed_loop
def test_the_shipped_merged_policy_passes_the_start_up_check():
    from eval.controllers import parse_controller
    from eval.startup import startup_check

    result = startup_check(parse_controller("diffusion")[1])
    assert result["passed"], result


def test_split_first_layer_equals_the_concatenated_input():
    from diffusion.model import sinusoidal_embedding

    torch.manual_seed(0)
    cfg = DiffusionConfig()
    net = DiffusionNet(cfg)
    x, z = torch.randn(64, cfg.action_dim), torch.randn(64, cfg.latent_dim)
    t = torch.randint(0, cfg.steps, (64,))
    joined = torch.cat([x, z, sinusoidal_embedding(t, cfg.time_embedding)], dim=1)
    torch.testing.assert_close(net.denoise(x, z, t), net.denoiser(joined), rtol=1e-5, atol=1e-6)


def test_bf16_training_runs_on_this_cpu_and_learns_as_fp32(tmp_path):
    """--precision bf16 (autocast) trains where the CPU has AMX/AVX512-BF16: other numbers than
    fp32 (autocast is on), a validation loss within 5% of fp32's; the run records its device."""
    from biro_model.devices import cpu_has_bf16

    if not cpu_has_bf16():
        pytest.skip("this CPU has no native bf16 (bf16 is refused there: the CLI test checks that)")
    data = synthetic_dataset(tmp_path / "demo.h5", 6000, "rl", 0, episode_steps=300)
    results = {}
    for precision in ("fp32", "bf16"):
        cfg = TrainConfig(epochs=3, batch_size=500, lr_warmup_steps=5, save_every=3, precision=precision)
        results[precision] = train(data, tmp_path / precision, cfg, progress=False)
    assert results["bf16"]["final_val_mse"] != results["fp32"]["final_val_mse"]
    assert abs(results["bf16"]["final_val_mse"] / results["fp32"]["final_val_mse"] - 1) < 0.05
    info = checkpoint.load(tmp_path / "bf16" / "latest.pt")[3]
    assert info["device"] == "cpu" and info["train_config"]["precision"] == "bf16"


def test_a_missing_gpu_or_a_bad_device_is_refused_before_any_work(tmp_path, capsys):
    from eval.cli import main

    data = synthetic_dataset(tmp_path / "demo.h5", 1200, "rl", 0, episode_steps=300)
    if not torch.cuda.is_available():
        assert main(["train", "--data", str(data), "--device", "cuda", "--out", str(tmp_path / "a")]) == 2
        assert "no CUDA GPU" in capsys.readouterr().err
    assert main(["rl-train", "--device", "tpu", "--out", str(tmp_path / "b")]) == 2
    assert "expected one of auto, cpu, cuda" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
