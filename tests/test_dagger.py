"""DAgger: the student acts, the teacher labels from the clean observation, the run resumes."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from biro_model.contract import histories_from_episode
from biro_model.data.io import DatasetReader
from biro_model.data.recorder import Mixing, RecordConfig, record_demos
from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from biro_model.perturbations import parse_perturbations
from biro_model.robot_config import RobotConfig
from biro_model.shipped import portable_path
from biro_model.walk_batch import WalkConfig
from diffusion import checkpoint
from diffusion.config import DiffusionConfig, TrainConfig
from diffusion.train import train
from eval.controllers import DEFAULTS, StandController
from eval.dagger import DaggerConfig, dagger
from rl_teacher.policy import RLController

SMALL_CONTRACT = DiffusionConfig(
    latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16
)
TEACHER = str(DEFAULTS["rl"])
# Another RL teacher (trained pushed every 4 s), for push rounds labelled by a teacher of their own
PUSH_TEACHER = Path(__file__).parents[1] / "docs/results/teacher_push4/seed_0/teacher/policy.pt"
TINY = RecordConfig(speeds=(1.0,), terrains=("flat",), steps_per_cell=120, episode_s=1.5, num_envs=3, seed=4)


def _teacher(n, rate):
    return RLController(TEACHER)


def _stand(n, rate):
    return StandController()


def _read(path):
    with DatasetReader(path) as reader:
        return reader.read("states"), reader.read("actions"), reader.episodes(), reader.metadata


@pytest.mark.parametrize("perturb", ["", "obs_noise=1,push=0.5,push_every=0.5"])
def test_labels_are_the_teachers_action_on_the_clean_observation(tmp_path, perturb):
    walk = WalkConfig(perturb=parse_perturbations(perturb))
    config = RecordConfig(**{**vars(TINY), "keep_fallen": True})
    report = record_demos(
        _teacher,
        config,
        tmp_path / "d.h5",
        {"kind": "rl_dagger"},
        progress=False,
        walk=walk,
        mixing=Mixing(_stand, 0.3),
    )
    states, actions, episodes, meta = _read(tmp_path / "d.h5")
    assert meta["source"]["kind"] == "rl_dagger" and report["steps"] == len(states)
    assert 0.1 < report["cells"][0]["teacher_acted_share"] < 0.5
    teacher, robot = RLController(TEACHER), RobotConfig()
    for ep in episodes:
        obs = histories_from_episode(states[ep.start : ep.start + ep.length])
        label = np.clip(teacher.act(obs), robot.joint_lower, robot.joint_upper)
        np.testing.assert_allclose(actions[ep.start : ep.start + ep.length], label, atol=1e-6)
    # the standing student falls (a point-foot biped cannot stand still): its episodes are kept to the fall
    assert report["cells"][0]["fallen_episodes"] > 0 and len(states) > 0


def test_mixing_with_beta_one_equals_the_teacher_alone(tmp_path):
    alone = record_demos(_teacher, TINY, tmp_path / "a.h5", {"kind": "rl"}, progress=False)
    mixed = record_demos(_teacher, TINY, tmp_path / "b.h5", {"kind": "rl"}, progress=False, mixing=Mixing(_stand, 1.0))
    assert alone["steps"] == mixed["steps"] > 0
    for a, b in zip(_read(tmp_path / "a.h5")[:2], _read(tmp_path / "b.h5")[:2], strict=True):
        np.testing.assert_array_equal(a, b)


def test_dagger_round_labels_aggregates_fine_tunes_and_resumes(tmp_path, tiny_dagger):
    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    config = tiny_dagger
    out = tmp_path / "dagger"
    lines = []
    summary = dagger(str(student / "latest.pt"), TEACHER, [str(demos)], out, config, progress=False, log=lines.append)
    round_dir = out / "rounds" / "1"
    _states, _actions, episodes, meta = _read(round_dir / "labels.h5")
    assert meta["source"]["actor"]["beta"] == 0.5 and meta["source"]["labeller"]["kind"] == "rl"
    assert {ep.source for ep in episodes} == {"rl_dagger"}
    _, _, merged_episodes, _ = _read(round_dir / "aggregate.h5")
    assert {ep.source for ep in merged_episodes} == {"rl", "rl_dagger"}
    info = checkpoint.load(round_dir / "train" / "latest.pt")[3]
    assert info["init"] == str(student / "latest.pt") and info["train_config"]["obs_noise"] == 1.0
    before = checkpoint.load(student / "latest.pt")[1].state_dict()
    after = checkpoint.load(round_dir / "train" / "latest.pt")[1].state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)  # fine-tuned
    report = json.loads((round_dir / "report.json").read_text())
    assert report["startup_check"]["speeds"] and report["cells"][0]["terrain"] == "flat"
    assert summary["student"] == str(round_dir / "train" / "latest.pt") and lines
    # Run again with the same folder and settings: every stage is done, nothing is redone.
    stamp = (round_dir / "labels.h5").stat().st_mtime_ns
    again = dagger(str(student / "latest.pt"), TEACHER, [str(demos)], out, config, progress=False, log=lines.append)
    assert (round_dir / "labels.h5").stat().st_mtime_ns == stamp and again["student"] == summary["student"]
    # The same files by another path (a copy elsewhere) continue the run: compared by content.
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(demos, moved / "demos.h5")
    shutil.copy(student / "latest.pt", moved / "student.pt")
    again = dagger(str(moved / "student.pt"), TEACHER, [str(moved / "demos.h5")], out, config, progress=False)
    assert (round_dir / "labels.h5").stat().st_mtime_ns == stamp and again["student"] == summary["student"]
    with pytest.raises(ConfigError, match="other settings"):
        dagger(str(student / "latest.pt"), TEACHER, [str(demos)], out, DaggerConfig(rounds=2), progress=False)
    # Another student under the same name is another run, and the error names it.
    shutil.copy(round_dir / "train" / "latest.pt", moved / "student.pt")
    with pytest.raises(ConfigError, match="the student file's content"):
        dagger(str(moved / "student.pt"), TEACHER, [str(moved / "demos.h5")], out, config, progress=False)


def test_push_rounds_follow_the_recipe_pushed_at_their_own_speeds(tmp_path, tiny_dagger):
    from dataclasses import replace

    from biro_model.shipped import portable_path
    from eval.dagger import PushRounds

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    out, first = tmp_path / "dagger", str(student / "latest.pt")
    dagger(first, TEACHER, [str(demos)], out, tiny_dagger, progress=False)  # the recipe's round
    push = PushRounds(rounds=1, perturb="push=0.5,push_every=0.5", speeds=(0.3,), steps_per_cell=80)
    config = replace(tiny_dagger, push=push)
    assert config.total_rounds == 2 and config.env(2).speeds == (0.3,) and config.env(1).speeds == (1.0,)
    stamp = (out / "rounds" / "1" / "labels.h5").stat().st_mtime_ns
    summary = dagger(first, TEACHER, [str(demos)], out, config, progress=False)  # continues the same run
    assert (out / "rounds" / "1" / "labels.h5").stat().st_mtime_ns == stamp
    pushed = out / "rounds" / "2"
    stamp = (pushed / "labels.h5").stat().st_mtime_ns
    dagger(first, TEACHER, [str(demos)], out, config, progress=False)  # push rounds of their own settings continue
    assert (pushed / "labels.h5").stat().st_mtime_ns == stamp
    _states, _actions, episodes, meta = _read(pushed / "labels.h5")
    actor = meta["source"]["actor"]
    assert actor["push_round"] and actor["round"] == 2 and actor["beta"] == pytest.approx(0.25)
    recipe_student = portable_path(str(out / "rounds" / "1" / "train" / "latest.pt"))
    assert actor["checkpoint"] == recipe_student  # starts from the recipe's last student
    assert {ep.speed for ep in episodes} == {0.3}
    report = json.loads((pushed / "report.json").read_text())
    assert report["push_round"] and [c["speed"] for c in report["cells"]] == [0.3]
    _, _, merged, _ = _read(pushed / "aggregate.h5")
    assert len(merged) > len(_read(out / "rounds" / "1" / "aggregate.h5")[2])  # every label so far
    assert summary["student"] == str(pushed / "train" / "latest.pt")
    # The recipe's rounds cannot grow under a push round that follows them, nor the push rounds change.
    with pytest.raises(ConfigError, match="renumber"):
        dagger(first, TEACHER, [str(demos)], out, replace(config, rounds=2), progress=False)
    with pytest.raises(ConfigError, match=r"other settings \(push\)"):
        dagger(first, TEACHER, [str(demos)], out, replace(config, push=replace(push, speeds=(1.0,))), progress=False)
    with pytest.raises(ConfigError, match="push rounds"):
        PushRounds(rounds=-1)
    # --from with other push rounds starts from the recipe's rounds only and walks its own push rounds.
    faster = replace(config, push=replace(push, speeds=(1.0,)))
    dagger(first, TEACHER, [str(demos)], tmp_path / "faster", faster, progress=False, start_from=out)
    assert (tmp_path / "faster" / "rounds" / "1" / "labels.h5").samefile(out / "rounds" / "1" / "labels.h5")
    assert {ep.speed for ep in _read(tmp_path / "faster" / "rounds" / "2" / "labels.h5")[2]} == {1.0}
    assert {ep.speed for ep in _read(pushed / "labels.h5")[2]} == {0.3}  # the source's own, untouched
    dagger(first, TEACHER, [str(demos)], tmp_path / "faster", faster, progress=False, start_from=out)  # continues


def test_push_rounds_take_the_labels_of_their_own_teacher(tmp_path, tiny_dagger):
    from dataclasses import replace

    from eval.dagger import PushRounds

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    push_teacher = shutil.copy(PUSH_TEACHER, tmp_path / "push_teacher.pt")
    push = PushRounds(
        rounds=1, perturb="push=0.5,push_every=0.5", speeds=(0.3,), steps_per_cell=80, teacher=push_teacher
    )
    config, out, first = replace(tiny_dagger, push=push), tmp_path / "dagger", str(student / "latest.pt")
    dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    robot = RobotConfig()
    for r, labeller in ((1, TEACHER), (2, push_teacher)):  # the recipe's round, then the push round
        states, actions, episodes, meta = _read(out / "rounds" / str(r) / "labels.h5")
        assert meta["source"]["labeller"]["checkpoint"] == portable_path(labeller)
        ep = episodes[0]
        obs = histories_from_episode(states[ep.start : ep.start + ep.length])
        label = np.clip(RLController(labeller).act(obs), robot.joint_lower, robot.joint_upper)
        np.testing.assert_allclose(actions[ep.start : ep.start + ep.length], label, atol=1e-6)
    other = np.clip(RLController(TEACHER).act(obs), robot.joint_lower, robot.joint_upper)
    assert np.abs(actions[ep.start : ep.start + ep.length] - other).max() > 0.01  # not the run's teacher's
    settings = json.loads((out / "dagger.json").read_text())["settings"]
    assert settings["push"]["teacher"] == portable_path(push_teacher) and "push_teacher" in settings["inputs"]
    # The same file by another path continues the run; another push teacher is another run.
    moved = shutil.copy(push_teacher, tmp_path / "moved.pt")
    stamp = (out / "rounds" / "2" / "labels.h5").stat().st_mtime_ns
    dagger(first, TEACHER, [str(demos)], out, replace(config, push=replace(push, teacher=moved)), progress=False)
    assert (out / "rounds" / "2" / "labels.h5").stat().st_mtime_ns == stamp
    for teacher in (TEACHER, None):
        with pytest.raises(ConfigError, match="the push teacher file's content"):
            dagger(
                first, TEACHER, [str(demos)], out, replace(config, push=replace(push, teacher=teacher)), progress=False
            )
    with pytest.raises(ConfigError, match="no such file"):
        dagger(first, TEACHER, [str(demos)], tmp_path / "x", replace(config, push=replace(push, teacher="no.pt")))
    # --consolidate-labels labeller: every recorded label is found to be its own teacher's, and the
    # consolidation's noise is labelled by both teachers, each on its own samples.
    from biro_model.data.loader import DemoLoader
    from eval.relabel import sample_labellers

    labellers = sample_labellers([TEACHER, push_teacher], out / "rounds" / "2" / "aggregate.h5")
    for r, owner in ((1, 0), (2, 1)):
        obs, act = DemoLoader(out / "rounds" / str(r) / "labels.h5", split="all").arrays()
        np.testing.assert_array_equal(labellers.owners(obs, act), np.full(len(obs), owner))
    noisy = TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0, noise_labels="labeller")
    labelled = replace(config, consolidate=noisy)
    dagger(first, TEACHER, [str(demos)], out, labelled, progress=False)
    recorded = checkpoint.load(labelled.final_student(out))[3]["noise_teacher"]["per_sample"]
    assert [r["checkpoint"] for r in recorded] == [portable_path(TEACHER), portable_path(push_teacher)]


def test_the_student_acts_with_its_options_and_a_bad_option_fails_before_any_work(tmp_path, tiny_dagger):
    from dataclasses import replace

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    first = str(student / "latest.pt")
    bad = tmp_path / "bad"
    with pytest.raises(ConfigError, match="eta"):
        dagger(first, TEACHER, [str(demos)], bad, replace(tiny_dagger, student_options="eta=1"), progress=False)
    assert not bad.exists()
    config = replace(tiny_dagger, student_options="sampler=ddim&steps=2&eta=1")
    out = tmp_path / "dagger"
    dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    actor = _read(out / "rounds" / "1" / "labels.h5")[3]["source"]["actor"]
    assert actor["options"] == {"sampler": "ddim", "steps": "2", "eta": "1"}
    with pytest.raises(ConfigError, match=r"other settings \(student_options\)"):
        dagger(first, TEACHER, [str(demos)], out, tiny_dagger, progress=False)  # acting otherwise is another run


def test_a_consolidation_after_clean_rounds_is_the_final_student_and_resumes(tmp_path, tiny_dagger):
    """--obs-noise 0 --consolidate N: the rounds fine-tune on clean observations, then the last round's
    student trains on with the last aggregate under noise; added to a finished run it redoes no round,
    run again it redoes nothing, and changed after it is done it is another run; its noisy
    observations may be labelled by the teacher."""
    from dataclasses import replace

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    first, out = str(student / "latest.pt"), tmp_path / "dagger"
    clean = replace(tiny_dagger, train=replace(tiny_dagger.train, obs_noise=0.0))
    dagger(first, TEACHER, [str(demos)], out, clean, progress=False)
    round_dir = out / "rounds" / "1"
    stamp = (round_dir / "train" / "latest.pt").stat().st_mtime_ns
    noisy = replace(clean.train, obs_noise=1.0, epochs=2)
    config = replace(clean, consolidate=noisy)
    summary = dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    final = round_dir / "consolidate" / "latest.pt"
    assert summary["student"] == str(final) == str(config.final_student(out))
    assert (round_dir / "train" / "latest.pt").stat().st_mtime_ns == stamp  # no round redone
    info = checkpoint.load(final)[3]
    assert info["init"] == str(round_dir / "train" / "latest.pt") and info["train_config"]["obs_noise"] == 1.0
    assert info["train_config"]["epochs"] == 2
    assert checkpoint.load(round_dir / "train" / "latest.pt")[3]["train_config"]["obs_noise"] == 0.0
    before = checkpoint.load(round_dir / "train" / "latest.pt")[1].state_dict()
    after = checkpoint.load(final)[1].state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)  # trained on
    report = json.loads((round_dir / "consolidate" / "report.json").read_text())
    assert report["consolidation"] and report["student"] == str(final) and report["startup_check"]["speeds"]
    assert summary["consolidation"] == report
    stamp = final.stat().st_mtime_ns
    again = dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    assert final.stat().st_mtime_ns == stamp and again["student"] == str(final)
    with pytest.raises(ConfigError, match=r"other settings \(consolidate\)"):
        dagger(first, TEACHER, [str(demos)], out, replace(config, consolidate=replace(noisy, epochs=3)), progress=False)
    # Without a consolidation the run's final student is its last round's.
    assert clean.final_student(out) == round_dir / "train" / "latest.pt"
    # A run recorded before the training settings named their noise labels continues as this one.
    state = json.loads((out / "dagger.json").read_text())
    for key in ("train", "consolidate"):
        del state["settings"][key]["noise_labels"]
    (out / "dagger.json").write_text(json.dumps(state))
    dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    assert final.stat().st_mtime_ns == stamp
    # Teacher labels for the consolidation's noisy observations (--consolidate-labels teacher).
    labelled = replace(config, consolidate=replace(noisy, noise_labels="teacher"))
    dagger(first, TEACHER, [str(demos)], tmp_path / "labelled", labelled, progress=False)
    info = checkpoint.load(labelled.final_student(tmp_path / "labelled"))[3]
    done = info["train_config"]
    assert done["noise_labels"] == "teacher" and done["obs_noise"] == 1.0
    assert info["noise_teacher"]["checkpoint"] == portable_path(TEACHER)  # the run names its labeller


def test_a_killed_labelling_continues_after_its_last_cell_to_the_same_labels(tmp_path, tiny_dagger, monkeypatch):
    """Interrupted in its second cell, a round's labelling keeps the first in its partial file; run
    again it records only the second, to the labels of an uninterrupted run; a partial file it cannot
    read is started again, and no partial file is left behind."""
    from dataclasses import replace

    from biro_model.data import recorder
    from biro_model.data.io import partial_paths

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    first, config = str(student / "latest.pt"), replace(tiny_dagger, speeds=(0.3, 1.0))
    dagger(first, TEACHER, [str(demos)], tmp_path / "whole", config, progress=False)
    whole = _read(tmp_path / "whole" / "rounds" / "1" / "labels.h5")[:2]

    cell_job, calls = recorder._record_cell_job, []

    def interrupted_in_the_second_cell(job):
        calls.append(job[3])  # the cell's speed
        if len(calls) == 2:
            raise KeyboardInterrupt
        return cell_job(job)

    monkeypatch.setattr(recorder, "_record_cell_job", interrupted_in_the_second_cell)
    out = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    labels = out / "rounds" / "1" / "labels.h5"
    (kept,) = partial_paths(labels)
    with DatasetReader(kept, allow_incomplete=True) as reader:
        assert [c["speed"] for c in reader.metadata["record_cells"]] == [0.3]
    calls.clear()
    monkeypatch.setattr(recorder, "_record_cell_job", lambda job: calls.append(job[3]) or cell_job(job))
    dagger(first, TEACHER, [str(demos)], out, config, progress=False)
    assert calls == [1.0] and not partial_paths(labels)  # only the unfinished cell walked again
    for a, b in zip(whole, _read(labels)[:2], strict=True):
        np.testing.assert_array_equal(a, b)

    # A partial file cut short (killed in the middle of a write) is started again, with a line saying so.
    out = tmp_path / "cut"
    (out / "rounds" / "1").mkdir(parents=True)
    (out / "rounds" / "1" / ".labels.h5.x.partial").write_bytes(b"not an HDF5 file")
    lines: list[str] = []
    calls.clear()
    dagger(first, TEACHER, [str(demos)], out, config, progress=False, log=lines.append)
    assert calls == [0.3, 1.0] and any("labelling from the first cell" in line for line in lines)
    assert not partial_paths(out / "rounds" / "1" / "labels.h5")
    for a, b in zip(whole, _read(out / "rounds" / "1" / "labels.h5")[:2], strict=True):
        np.testing.assert_array_equal(a, b)


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_from_consolidates_the_same_rounds_again_with_another_seed(tmp_path, tiny_dagger):
    """--from RUN: a new folder starts with RUN's finished rounds (no round walked or trained again, RUN
    untouched) and consolidates them: with the run's seed to RUN's own weights, with --consolidate-seed
    to others; run again it continues; a run it would not continue is refused before any work."""
    from dataclasses import replace

    demos = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    student = tmp_path / "student"
    train(demos, student, TrainConfig(epochs=1, batch_size=500, save_every=1), model_cfg=SMALL_CONTRACT, progress=False)
    first, source = str(student / "latest.pt"), tmp_path / "source"
    config = replace(tiny_dagger, consolidate=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0))
    dagger(first, TEACHER, [str(demos)], source, config, progress=False)
    kept = {p: p.stat().st_mtime_ns for p in source.rglob("*") if p.is_file()}

    def weights(out):
        return checkpoint.load(config.final_student(out))[1].state_dict()

    def run(out, cfg=config, start=source):
        return dagger(first, TEACHER, [str(demos)], out, cfg, progress=False, start_from=start)

    same = run(tmp_path / "same")
    assert (tmp_path / "same" / "rounds" / "1" / "labels.h5").samefile(source / "rounds" / "1" / "labels.h5")
    assert _equal(weights(source), weights(tmp_path / "same"))
    assert same["rounds"][0]["student"] == str(tmp_path / "same" / "rounds" / "1" / "train" / "latest.pt")
    reseeded = run(tmp_path / "seed5", replace(config, consolidate_seed=5))
    assert checkpoint.load(reseeded["student"])[3]["train_config"]["seed"] == 5
    assert not _equal(weights(source), weights(tmp_path / "seed5"))
    state = json.loads((tmp_path / "seed5" / "dagger.json").read_text())
    assert state["from"] == portable_path(source) and state["settings"]["consolidate_seed"] == 5
    assert {p: p.stat().st_mtime_ns for p in source.rglob("*") if p.is_file()} == kept  # the source untouched
    stamp = Path(reseeded["student"]).stat().st_mtime_ns
    run(tmp_path / "seed5", replace(config, consolidate_seed=5))  # the same command continues: nothing redone
    assert Path(reseeded["student"]).stat().st_mtime_ns == stamp
    with pytest.raises(ConfigError, match=r"source/dagger.json: a DAgger run with other settings \(seed\); --from"):
        run(tmp_path / "other", replace(config, seed=1))
    assert not (tmp_path / "other").exists()
    with pytest.raises(ConfigError, match="not a DAgger run folder"):
        run(tmp_path / "nothing", start=tmp_path / "student")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match=r"a folder with files but no dagger\.json"):
        run(tmp_path / "full")
    with pytest.raises(ConfigError, match=r"other settings \(consolidate_seed\)"):  # a done consolidation is kept
        dagger(first, TEACHER, [str(demos)], source, replace(config, consolidate_seed=5), progress=False)
