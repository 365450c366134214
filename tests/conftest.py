import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def tiny_dagger():
    """One DAgger round of seconds: flat ground at 1 m/s, two robots, a one-epoch fine-tune, no push round,
    no consolidation."""
    from diffusion.config import TrainConfig
    from eval.dagger import DaggerConfig, PushRounds

    return DaggerConfig(
        rounds=1,
        terrains=("flat",),
        speeds=(1.0,),
        steps_per_cell=100,
        episode_s=1.0,
        num_envs=2,
        perturb="obs_noise=1",
        train=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0),
        report_episodes=1,
        report_duration=0.5,
        push=PushRounds(rounds=0),
        consolidate=None,
    )
