"""The delay stage (the retired diffusion_dagger_delay's recipe): it starts from the first run's last
round, consolidates on its own last aggregate and resumes; the seed study runs it as a third stage
after the noisy rounds it started from."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from biro_model.provenance import file_fingerprint
from biro_model.shipped import portable_path
from diffusion import checkpoint
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.train import train
from eval.controllers import DEFAULTS
from eval.dagger import PushRounds, dagger
from eval.delay_stage import DelayStage, consolidated, first_run_outputs, run_delay_stage

TEACHER = str(DEFAULTS["rl"])
TINY = DiffusionConfig(latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16)


def test_the_stage_starts_from_the_first_runs_last_round_consolidates_and_resumes(tmp_path, tiny_dagger):
    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=TINY, progress=False)
    first = tmp_path / "first"
    dagger(str(student / "latest.pt"), TEACHER, [str(demos)], first, tiny_dagger, progress=False)
    push = PushRounds(rounds=1, perturb="push=0.5,push_every=0.5,delay=1:2", speeds=(0.3, 1.0), steps_per_cell=80)
    stage = DelayStage(
        dagger=replace(tiny_dagger, beta0=0.0, perturb="delay=2", push=push),
        consolidate=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0),
    )
    out = tmp_path / "delay"
    summary = run_delay_stage(first, 1, TEACHER, out, stage, seed=5, progress=False, log=lambda *a: None)
    settings = json.loads((out / "dagger" / "dagger.json").read_text())["settings"]
    start, aggregate = first_run_outputs(first, 1)
    assert settings["student"] == portable_path(str(start)) and settings["demos"] == [portable_path(str(aggregate))]
    assert settings["seed"] == 5 and settings["beta0"] == 0.0 and settings["push"]["speeds"] == [0.3, 1.0]
    delayed, delayed_aggregate = first_run_outputs(out / "dagger", 2)
    final = consolidated(out)
    assert summary["student"] == str(final) and len(summary["rounds"]) == 2
    info = checkpoint.load(final)[3]
    assert info["init"] == str(delayed) and info["train_config"]["seed"] == 5
    assert info["train_config"]["obs_noise"] == 1.0
    before, after = (checkpoint.load(p)[1].state_dict() for p in (delayed, final))
    assert any(not torch.equal(before[k], after[k]) for k in before)  # consolidated, not copied
    done = json.loads((out / "consolidate" / "done.json").read_text())
    assert done["seed"] == 5 and done["config"]["epochs"] == 1
    # Run again: every round and the consolidation are kept, nothing is trained again.
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*.pt")}
    again = run_delay_stage(first, 1, TEACHER, out, stage, seed=5, progress=False, log=lambda *a: None)
    assert again["student"] == summary["student"] and {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # The same folder under another seed is another run, refused by name.
    with pytest.raises(ConfigError, match="other settings"):
        run_delay_stage(first, 1, TEACHER, out, stage, seed=6, progress=False, log=lambda *a: None)
    assert delayed_aggregate.exists()


@pytest.mark.slow
@pytest.mark.parametrize("chunk", [(1, 1), (2, 2)], ids=["single_step", "chunked"])
def test_seed_study_evaluates_the_delay_stage_as_a_third_stage(tmp_path, tiny_dagger, chunk):
    """Every stage of the recipe keeps the student's network: a chunked student (make chunks) stays
    chunked through its DAgger rounds and the consolidation."""
    from eval.evaluate import EvalConfig
    from eval.seed_stages import stage_checkpoint
    from eval.seed_study import seed_study

    data = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    stage = DelayStage(
        dagger=replace(tiny_dagger, beta0=0.0, perturb="delay=2"),
        consolidate=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0),
    )
    eval_cfg = EvalConfig(terrains=("flat",), speeds=(1.0,), episodes=1, duration=0.5)
    model_cfg = replace(TINY, horizon=chunk[0], execute=chunk[1])
    kwargs = dict(model_cfg=model_cfg, progress=False, dagger_cfg=tiny_dagger, teacher=TEACHER)
    train_cfg = TrainConfig(epochs=1, batch_size=500, save_every=1)
    record = seed_study(data, tmp_path / "study", (2,), train_cfg, eval_cfg, **kwargs, delay=stage)
    assert [(c["stage"], len(c["success_per_seed"])) for c in record["cells"]] == [
        ("student", 1), ("dagger", 1), ("delay", 1)
    ]  # fmt: skip
    assert record["delays"][2]["student"] == str(consolidated(tmp_path / "study" / "seed_2" / "delay"))
    for stage in ("student", "dagger", "delay"):
        where = stage_checkpoint(tmp_path / "study", 2, stage, tiny_dagger)
        config = checkpoint.config_of(checkpoint.read_payload(where))
        assert (config.horizon, config.execute) == chunk
    assert (
        record["delay"]["consolidate"]["epochs"] == 1 and (tmp_path / "study" / "seed_2" / "eval_delay.json").exists()
    )
    # The rounds start from best.pt's EMA weights alone, as `make dagger` from a shipped policy.pt.
    seed_folder = tmp_path / "study" / "seed_2"
    start = checkpoint.read_payload(seed_folder / "student.pt")
    assert "ema" not in start and "optimizer" not in start
    ema = checkpoint.read_payload(seed_folder / "best.pt")["ema"]
    assert all(torch.equal(start["model"][k], ema[k]) for k in ema)
    settings = json.loads((seed_folder / "dagger" / "dagger.json").read_text())["settings"]
    assert settings["inputs"]["student"] == file_fingerprint(seed_folder / "student.pt")
    with pytest.raises(ConfigError, match="needs --dagger"):
        seed_study(data, tmp_path / "other", (2,), train_cfg, eval_cfg, model_cfg=TINY, progress=False, delay=stage)


@pytest.mark.slow
def test_seeds_recipe_stages_side_by_side_equal_one_after_another(tmp_path, tiny_dagger):
    """--workers 2 runs two seeds' DAgger rounds and delay stages in worker processes: the same
    weights as in this process with the same torch threads, each seed's stages in its own folder."""
    import os

    from biro_model.parallel import Backend
    from eval.seed_stages import recipe_stages, stage_checkpoint

    data = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    stage = DelayStage(
        dagger=replace(tiny_dagger, beta0=0.0, perturb="delay=2"),
        consolidate=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0),
    )
    for where in ("here", "workers"):
        for seed in (0, 1):
            cfg = TrainConfig(epochs=1, batch_size=500, save_every=1, seed=seed)
            train(data, tmp_path / where / f"seed_{seed}", cfg, model_cfg=TINY, progress=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // 2))  # as each of the two workers: the same float sums
    try:
        recipe_stages(tmp_path / "here", str(data), TEACHER, tiny_dagger, stage, (0, 1), None, False)
    finally:
        torch.set_num_threads(threads)
    workers = recipe_stages(
        tmp_path / "workers", str(data), TEACHER, tiny_dagger, stage, (0, 1), Backend(workers=2), False
    )
    assert sorted(workers[0]) == sorted(workers[1]) == [0, 1]
    for seed in (0, 1):
        assert workers[1][seed]["student"] == str(consolidated(tmp_path / "workers" / f"seed_{seed}" / "delay"))
        for name in ("dagger", "delay"):
            a, b = (
                checkpoint.load(stage_checkpoint(tmp_path / w, seed, name, tiny_dagger))[1].state_dict()
                for w in ("here", "workers")
            )
            assert all(torch.equal(a[k], b[k]) for k in a), (seed, name)
    seeds_apart = [checkpoint.load(stage_checkpoint(tmp_path / "workers", s, "delay"))[1].state_dict() for s in (0, 1)]
    assert any(not torch.equal(seeds_apart[0][k], seeds_apart[1][k]) for k in seeds_apart[0])
