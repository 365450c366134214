"""Action chunks: the loader's future actions stay inside episodes, the fast path samples chunks as
the reference does, and a chunked controller runs receding horizon (executes k, samples again)."""

import numpy as np
import pytest
import torch

from biro_model.data.io import DatasetReader
from biro_model.data.loader import DemoLoader
from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.fast_sampler import FastSampler
from diffusion.model import DiffusionNet
from diffusion.policy import DiffusionController
from diffusion.samplers import ddim_sample, ddpm_sample
from diffusion.schedule import make_schedule
from diffusion.train import train

SMALL_CHUNKS = DiffusionConfig(
    latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16, horizon=4, execute=2
)


def test_a_chunk_is_the_next_actions_of_its_own_episode(tmp_path):
    data = synthetic_dataset(tmp_path / "d.h5", 900, "rl", 0, episode_steps=300)
    with DatasetReader(data) as reader:
        actions, episodes = reader.read("actions"), reader.episodes()
    single = DemoLoader(data, "all")
    chunks = DemoLoader(data, "all", horizon=3)
    obs1, act1 = single.arrays()
    obs3, act3 = chunks.arrays()
    np.testing.assert_array_equal(obs1, obs3)  # the same observations
    assert act3.shape == (900, 18)
    np.testing.assert_array_equal(act3[:, :6], act1)  # the first action of a chunk is the step's own
    for ep in episodes:
        last = ep.start + ep.length - 1
        np.testing.assert_array_equal(act3[ep.start, 6:12], actions[ep.start + 1])
        # at an episode's end the chunk repeats its last action, never the next episode's first
        np.testing.assert_array_equal(act3[last].reshape(3, 6), np.tile(actions[last], (3, 1)))
        np.testing.assert_array_equal(act3[last - 1, 6:12], actions[last])
    with pytest.raises(Exception, match="horizon"):
        DemoLoader(data, "all", horizon=0)


def test_execute_longer_than_the_horizon_is_refused():
    with pytest.raises(ConfigError, match="execute: expected <= horizon"):
        DiffusionConfig(horizon=2, execute=3)
    assert DiffusionConfig(horizon=4).chunk_dim == 24 and DiffusionConfig().chunk_dim == 6


@pytest.mark.parametrize("sampler", ["ddpm", "ddim10"])
def test_the_fast_path_samples_chunks_as_the_reference(sampler):
    torch.manual_seed(0)
    cfg = DiffusionConfig(horizon=8, execute=4)
    net, schedule = DiffusionNet(cfg).eval(), make_schedule(cfg)
    obs = torch.randn(3, 150)
    steps = 60 if sampler == "ddpm" else 10
    noise = torch.randn(steps + 1, 3, 48)
    if sampler == "ddpm":
        ref, fast = ddpm_sample(net, schedule, obs, noise=noise), FastSampler(net, schedule)
    else:
        ref, fast = ddim_sample(net, schedule, obs, steps=10, noise=noise), FastSampler(net, schedule, ddim_steps=10)
    batch = fast.sample_batch(obs.numpy(), noise.numpy())
    assert batch.shape == (3, 48) and np.abs(batch - ref.numpy()).max() < 1e-4


def test_a_chunked_policy_trains_and_runs_receding_horizon(tmp_path):
    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    train(data, tmp_path / "run", TrainConfig(epochs=1, batch_size=500), model_cfg=SMALL_CHUNKS, progress=False)
    policy = DiffusionController(str(tmp_path / "run" / "latest.pt"), sampler="ddim", steps=4)
    assert (policy.net.config.horizon, policy.net.config.execute) == (4, 2)
    sampled = []
    real = policy._sample
    policy._sample = lambda obs, robots: sampled.append(list(robots)) or real(obs, robots)  # count, then sample
    obs = np.random.default_rng(0).normal(size=(3, 150))
    first = policy.act(obs)
    second = policy.act(obs)
    assert sampled == [[0, 1, 2]] and first.shape == (3, 6)
    np.testing.assert_array_equal(first, policy.chunks._plan[:, 0])  # the chunk's first two actions, in order
    np.testing.assert_array_equal(second, policy.chunks._plan[:, 1])
    policy.act(obs)  # after k = 2 steps every robot samples its next chunk
    policy.reset(np.array([1]))  # robot 1 starts a new episode: the rest of its chunk is dropped
    policy.act(obs)
    assert sampled == [[0, 1, 2], [0, 1, 2], [1]]
    # Fine-tuning keeps the checkpoint's chunks; asking for others is refused before any epoch.
    with pytest.raises(ConfigError, match="keeps its network"):
        train(
            data,
            tmp_path / "ft",
            TrainConfig(epochs=1),
            model_cfg=DiffusionConfig(),
            init=str(tmp_path / "run" / "latest.pt"),
        )
    assert not (tmp_path / "ft").exists()


def test_a_chunked_checkpoint_walks_through_the_cli(tmp_path, capsys):
    """train --horizon/--execute, then eval selects the checkpoint like any other (closed loop in
    MuJoCo for one second: this tiny policy is not expected to walk)."""
    import json

    from eval.cli import main

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    run = tmp_path / "run"
    argv = ["train", "--data", str(data), "--epochs", "1", "--batch", "500", "--horizon", "4", "--execute", "2"]
    assert main([*argv, "--out", str(run), "--json"]) == 0
    capsys.readouterr()
    out = tmp_path / "eval"
    spec = f"diffusion:{run / 'latest.pt'}?sampler=ddim&steps=4"
    args = ["eval", "--controller", spec, "--terrains", "flat", "--speeds", "0.3", "--episodes", "1", "--duration", "1"]
    assert main([*args, "--out", str(out), "--json"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["cells"][0]["episodes"] == 1


def test_temporal_ensembling_averages_the_overlapping_chunks_of_each_robot():
    from diffusion.ensemble import TemporalEnsemble

    step = {"t": 0}

    def sample(obs, robots):  # chunk sampled at step t: action i is 10 t + i, robot r adds 1000 r
        t = step["t"]
        return np.array([[[1000 * r + 10 * t + i] * 6 for i in range(3)] for r in robots], dtype=float)

    ensemble = TemporalEnsemble(horizon=3, weight=0.0)
    obs = np.zeros((2, 150))
    outputs = []
    for t in range(4):
        step["t"] = t
        if t == 3:
            ensemble.reset(np.array([1]))  # robot 1 starts again: only its newest chunk counts
        outputs.append(ensemble.act(obs, sample)[:, 0])
    assert outputs[0].tolist() == [0, 1000]  # one chunk so far
    assert outputs[1].tolist() == [(10 + 1) / 2, 1000 + (10 + 1) / 2]  # chunks of t=1 (action 0), t=0 (action 1)
    assert outputs[2].tolist() == [(20 + 11 + 2) / 3, 1000 + 11]
    assert outputs[3].tolist() == [(30 + 21 + 12) / 3, 1030]
    older = TemporalEnsemble(horizon=3, weight=50.0)  # heavy weight on the oldest chunk
    for t in range(3):
        step["t"] = t
        out = older.act(obs, sample)[:, 0]
    assert out[0] == pytest.approx(2.0)  # the chunk of t=0, its action 2


def test_ensemble_and_execute_are_checked_before_any_work():
    from eval.controllers import parse_controller

    with pytest.raises(ConfigError, match="give execute or ensemble"):
        parse_controller("diffusion?ensemble=0&execute=1")
    with pytest.raises(ConfigError, match="ensemble: expected a number"):
        parse_controller("diffusion?ensemble=x")
