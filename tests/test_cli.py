import json
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import pytest

from eval.cli import main

ROOT = Path(__file__).resolve().parent.parent


def test_terrain_render_writes_a_png(tmp_path):
    out = tmp_path / "discrete.png"
    assert main(["terrain-render", "discrete", "-o", str(out), "--width", "320", "--height", "180"]) == 0
    image = imageio.imread(out)
    assert image.shape == (180, 320, 3) and image.std() > 10
    assert not list(tmp_path.glob("*.tmp*"))


def test_bad_spec_exits_non_zero_with_one_clear_message(tmp_path):
    out = tmp_path / "x.png"
    result = subprocess.run(
        [sys.executable, "-m", "eval.cli", "terrain-render", "slope:deg=steep", "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "key 'deg' expected a float, found 'steep'" in result.stderr
    assert "Traceback" not in result.stderr and not out.exists()


def test_rollout_video_and_json(tmp_path, capsys):
    video = tmp_path / "stand.gif"
    assert main(["rollout", "--seconds", "1", "--video", str(video), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["fall_cause"] in ("base_low", "tilt", "body_contact") and result["survival_s"] < 1.0
    assert 10 < len(imageio.mimread(video)) <= result["frames"]  # GIF merges the repeated last frames


def test_bench_env_smoke(capsys):
    assert main(["bench", "env", "--envs", "8", "--seconds", "0.2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in (
        "raw_physics_steps_per_s",
        "env_control_steps_per_s",
        "physics_steps_per_control_step",
        "ratio",
        "single_env_steps_per_s",
    ):
        assert result[key] > 0
    assert result["physics_steps_per_control_step"] == 4


def test_bench_rl_times_the_training_iteration_and_projects_make_teacher(capsys):
    """bench rl times rl-train's own rollout and update, and projects rl-train's default iterations."""
    from rl_teacher.train import TrainConfig

    assert main(["bench", "rl", "--envs", "8", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["num_envs"] == 8 and result["samples_per_iteration"] == 8 * 24
    assert result["iteration_s"] > 0
    minutes = result["iteration_s"] * TrainConfig().iterations / 60
    assert abs(result["projected_teacher_min"] - minutes) < 1e-9
    assert result["target_met"] == (minutes <= result["target_teacher_min"])


def test_rl_train_randomisation_sets_terms_over_the_teachers(tmp_path, capsys):
    """--randomisation changes the terms it names and keeps the rest of the teacher's recipe."""
    import torch

    from rl_teacher.config import TEACHER_RANDOMISATION

    out = tmp_path / "rl"
    args = ["rl-train", "--iterations", "1", "--envs", "8", "--randomisation", "push_every=4,delay=1"]
    assert main([*args, "--out", str(out), "--json"]) == 0
    config = json.loads(torch.load(out / "latest.pt", weights_only=True)["config_json"])
    perturb = config["env"]["perturb"]
    assert perturb["push_every"] == 4.0 and perturb["delay"] == 1
    assert tuple(perturb["friction"]) == TEACHER_RANDOMISATION.friction
    assert perturb["push"] == TEACHER_RANDOMISATION.push and perturb["obs_noise"] == TEACHER_RANDOMISATION.obs_noise


def test_rl_train_terrain_mix_is_checked_before_any_training(tmp_path, capsys):
    out = tmp_path / "rl"
    for mix, message in [
        (["flat@0.5", "rough@x"], "expected SPEC@WEIGHT with a weight > 0"),
        (["flat@0.5", "ruff@0.5"], "found 'ruff'"),
        (["flat@0.5", "rough@0.4"], "expected weights summing to 1"),
    ]:
        args = ["rl-train", "--iterations", "1", "--envs", "8", "--out", str(out)]
        assert main(args + [a for m in mix for a in ("--terrain", m)]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()


def test_rl_demos_record_their_perturbations(tmp_path, capsys):
    from biro_model.data.io import DatasetReader

    out = tmp_path / "pushed.h5"
    args = ["rl-demos", "--terrains", "flat", "--speeds", "0.3", "--steps", "200", "--episode-s", "2"]
    args += ["--envs", "4", "--perturb", "push=0.3,push_every=1", "--out", str(out), "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 200
    metadata = DatasetReader(out).metadata
    perturb = metadata["perturb"]
    assert perturb["push"] == 0.3 and perturb["push_every"] == 1.0 and perturb["friction"] is None
    # The default teacher is recorded as a shipped checkpoint, never as this machine's absolute path.
    assert metadata["source"]["checkpoint"] == "checkpoints/rl/policy.pt"


def test_rl_demos_with_an_actor_record_its_episodes_with_the_teachers_labels(tmp_path, capsys):
    import numpy as np

    from biro_model.data.io import DatasetReader
    from eval.controllers import StandController
    from rl_teacher.policy import DEFAULT_CHECKPOINT

    cell = ["--terrains", "flat", "--speeds", "0.3", "--steps", "150", "--episode-s", "3", "--envs", "4"]
    # The teacher as its own actor walks the teacher's own episodes: the plain recording's arrays.
    plain, itself = tmp_path / "plain.h5", tmp_path / "itself.h5"
    assert main(["rl-demos", *cell, "--out", str(plain), "--json"]) == 0
    assert main(["rl-demos", *cell, "--actor", f"rl:{DEFAULT_CHECKPOINT}", "--out", str(itself), "--json"]) == 0
    with DatasetReader(plain) as a, DatasetReader(itself) as b:
        assert np.array_equal(a.read("states"), b.read("states"))
        assert np.array_equal(a.read("actions"), b.read("actions"))
        assert b.metadata["source"]["kind"] == "rl_dagger" and b.metadata["source"]["actor"]["kind"] == "rl"
    capsys.readouterr()
    # `stand` walks (and falls within about a second); the teacher's labels are steps, not its pose.
    stood = tmp_path / "stand.h5"
    assert main(["rl-demos", *cell, "--actor", "stand", "--out", str(stood), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cells"][0]["fallen_episodes"] >= 4 and report["steps"] == 150  # every robot of a round fell
    with DatasetReader(stood) as reader:
        source = reader.metadata["source"]
        assert source["actor"] == {"kind": "stand", "checkpoint": None, "beta": 0.0}
        assert max(ep.length for ep in reader.episodes()) < 75  # under 1.5 s at 50 Hz: each fell
        assert np.abs(reader.read("actions") - StandController().q0).max() > 0.2


def test_demo_noise_backoff_out_of_range_is_refused(tmp_path, capsys):
    out = tmp_path / "demos.h5"
    assert main(["mpc-demos", "--noise-backoff", "1.5", "--out", str(out)]) == 2
    assert "noise_backoff_fall_rate: expected 0 <= rate < 1" in capsys.readouterr().err
    assert not out.exists()


def _defaults(command: str, *required: str) -> dict:
    from eval.cli import build_parser

    return vars(build_parser().parse_args([command, *required]))


def test_every_cli_default_is_its_config_dataclass_default():
    from biro_model.data.recorder import RecordConfig
    from diffusion.config import TrainConfig as DiffusionTrainConfig
    from eval.dagger import DaggerConfig
    from eval.evaluate import EvalConfig
    from eval.robustness import RobustnessConfig
    from mpc_teacher.tuning import TuneConfig
    from rl_teacher.train import TrainConfig as RLTrainConfig

    rl, rc, dt, dg = RLTrainConfig(), RecordConfig(), DiffusionTrainConfig(), DaggerConfig()
    checks = {
        ("rl-train",): {
            "iterations": rl.iterations,
            "envs": rl.env.num_envs,
            "seed": rl.seed,
            "out": rl.out_dir,
            "save_every": rl.save_every,
        },
        ("train", "--data", "d.h5", "--out", "o"): {
            "epochs": dt.epochs,
            "batch": dt.batch_size,
            "lr": dt.lr,
            "ema": dt.ema_decay,
            "seed": dt.seed,
            "save_every": dt.save_every,
            "obs_noise": dt.obs_noise,
        },
        ("dagger", "--demos", "d.h5", "--out", "o"): {
            "rounds": dg.rounds,
            "beta0": dg.beta0,
            "beta_decay": dg.beta_decay,
            "steps": dg.steps_per_cell,
            "episode_s": dg.episode_s,
            "envs": dg.num_envs,
            "epochs": dg.train.epochs,
            "lr": dg.train.lr,
            "seed": dg.seed,
            "obs_noise": dg.train.obs_noise,
        },
        ("eval", "--controller", "rl", "--out", "o"): {
            "episodes": EvalConfig().episodes,
            "duration": EvalConfig().duration,
            "seed": EvalConfig().seed,
        },
        ("robustness", "--controller", "rl", "--out", "o"): {
            "episodes": RobustnessConfig().episodes,
            "duration": RobustnessConfig().duration,
        },
        ("mpc-tune", "--out", "o"): {
            k: getattr(TuneConfig(), k)
            for k in ("trials", "population", "episodes", "duration", "eval_seed", "seed", "workers")
        },
    }
    for demo in ("rl-demos", "mpc-demos"):
        checks[(demo, "--out", "o")] = {
            "steps": rc.steps_per_cell,
            "seed": rc.seed,
            "action_noise": rc.action_noise,
            "noise_backoff": rc.noise_backoff_fall_rate,
            "control_hz": rc.control_hz,
            "envs": rc.num_envs,
            "episode_s": rc.episode_s,
        }
    for argv, expected in checks.items():
        parsed = _defaults(*argv)
        assert {k: parsed[k] for k in expected} == expected, argv[0]


RL = "checkpoints/rl/policy.pt"
DIFFUSION = "checkpoints/diffusion_merged/policy.pt"
PUSH_TEACHER = "docs/results/teacher_push4/seed_0/teacher/policy.pt"  # another RL teacher
# A user's mistakes, each to end in one line on stderr and exit code 2, with nothing written.
MISTAKES = {
    "eval_episodes_0": (["eval", "--controller", "stand", "--episodes", "0"], "--episodes"),
    "eval_episodes_negative": (["eval", "--controller", "stand", "--episodes", "-1"], "--episodes"),
    "eval_duration_negative": (["eval", "--controller", "stand", "--duration", "-3"], "--duration"),
    "eval_speed_outside_range": (["eval", "--controller", "stand", "--speeds", "5"], "command range"),
    "eval_bad_terrain": (["eval", "--controller", "stand", "--terrains", "lava"], "lava"),
    "eval_bad_sweep": (["eval", "--controller", "stand", "--sweep", "slope"], "--sweep"),
    "eval_sweep_unknown_key": (["eval", "--controller", "stand", "--sweep", "slope:height=1..2"], "unknown key"),
    "seed_study_bad_sweep": (["seed-study", "--data", "D", "--sweep", "slope:deg=a..b"], "--sweep"),
    "seed_study_missing_data": (["seed-study", "--data", "nowhere.h5"], "no such file"),
    "seed_study_bad_seeds": (["seed-study", "--data", "D", "--seeds", "1,1"], "distinct seeds"),
    "seed_study_mpc_labels": (["seed-study", "--data", "D", "--dagger", "--teacher", "mpc"], "only the RL teacher"),
    "seed_study_rounds_without_dagger": (["seed-study", "--data", "D", "--rounds", "2"], "only with --dagger"),
    "seed_study_delay_without_dagger": (["seed-study", "--data", "D", "--delay-stage"], "only with --dagger"),
    "seed_study_push_steps_without_dagger": (["seed-study", "--data", "D", "--push-steps", "9"], "only with --dagger"),
    "seed_study_push_perturb_without_dagger": (
        ["seed-study", "--data", "D", "--push-perturb", "push=0.5"],
        "only with --dagger",
    ),
    "seed_study_push_perturb_bad": (["seed-study", "--data", "D", "--dagger", "--push-perturb", "pushes=1"], "pushes"),
    "dagger_push_teacher_mpc": (["dagger", "--demos", "D", "--out", "o", "--push-teacher", "mpc"], "only the RL"),
    "dagger_push_teacher_missing": (
        ["dagger", "--demos", "D", "--out", "o", "--push-teacher", "rl:nowhere.pt"],
        "--push-teacher 'rl:nowhere.pt': nowhere.pt: no such file",
    ),
    "dagger_push_teacher_not_rl": (
        ["dagger", "--demos", "D", "--out", "o", "--push-teacher", f"rl:{DIFFUSION}"],
        "a diffusion checkpoint, expected rl",
    ),
    "seed_study_push_teacher_without_dagger": (
        ["seed-study", "--data", "D", "--push-teacher", f"rl:{RL}"],
        "only with --dagger",
    ),
    "seed_study_dagger_rounds_0": (["seed-study", "--data", "D", "--dagger", "--rounds", "0"], "rounds"),
    "steps_not_a_number": (["eval", "--controller", "diffusion?steps=abc"], "steps"),
    "unknown_option": (["eval", "--controller", "diffusion?temperature=2"], "unknown option"),
    "eta_above_1": (["eval", "--controller", "diffusion?sampler=ddim&eta=2"], "eta: expected a number in [0, 1]"),
    "eta_without_ddim": (["eval", "--controller", "diffusion?eta=1"], "only the ddim sampler takes eta"),
    "rl_checkpoint_as_diffusion": (["eval", "--controller", f"diffusion:{RL}"], "a rl checkpoint, expected diffusion"),
    "diffusion_checkpoint_as_rl": (["eval", "--controller", f"rl:{DIFFUSION}"], "a diffusion checkpoint, expected rl"),
    "not_a_checkpoint": (["eval", "--controller", "diffusion:README.md"], "not a readable checkpoint"),
    "missing_checkpoint": (["eval", "--controller", "bc:nowhere.pt"], "no such checkpoint"),
    "train_epochs_negative": (["train", "--data", "D", "--epochs", "-2"], "epochs"),
    "train_batch_0": (["train", "--data", "D", "--batch", "0"], "batch_size"),
    "train_lr_negative": (["train", "--data", "D", "--lr", "-1"], "lr"),
    "train_net_unknown_key": (["train", "--data", "D", "--net", "width=3"], "--net: unknown key 'width'"),
    "train_net_not_whole": (["train", "--data", "D", "--net", "latent_dim=1.5"], "expected a whole number"),
    "train_net_0": (["train", "--data", "D", "--net", "denoiser_layers=0"], "denoiser_layers: expected >= 1"),
    "seed_study_net_unknown_key": (["seed-study", "--data", "D", "--net", "layers=2"], "--net: unknown key"),
    "demos_noise_negative": (["rl-demos", "--action-noise", "-1"], "action_noise"),
    "demos_envs_0": (["rl-demos", "--envs", "0"], "num_envs"),
    "demos_steps_0": (["rl-demos", "--steps", "0"], "steps_per_cell"),
    "demos_share_without_actor": (["rl-demos", "--teacher-share", "0.5"], "--teacher-share applies only with --actor"),
    "demos_share_above_1": (["rl-demos", "--actor", "stand", "--teacher-share", "1.5"], "expected 0 <= beta <= 1"),
    "demos_unknown_actor": (["rl-demos", "--actor", "walker"], "controller 'walker': expected one of"),
    "study_known_malformed": (["seed-study", "--data", "D", "--known", "0:table.json"], "expected SEED:RESULTS.json"),
    "study_known_missing": (["seed-study", "--data", "D", "--known", "0:none.json:student=a"], "not an eval results"),
    "mpc_first_swing_twice": (["mpc-demos", "--first-swing", "left", "--first-swing-of", "D"], "not both"),
    "tune_population_2": (["mpc-tune", "--population", "2"], "--population"),
    "rl_train_randomisation_unknown": (["rl-train", "--randomisation", "pushes=1"], "unknown key 'pushes'"),
    "rl_train_randomisation_bad": (["rl-train", "--randomisation", "push_every=0"], "push_every > 0"),
    "dagger_consolidate_noise_without_one": (
        ["dagger", "--demos", "D", "--consolidate", "0", "--consolidate-noise", "0.5"],
        "--consolidate 0 has none",
    ),
    "dagger_consolidate_seed_without_one": (
        ["dagger", "--demos", "D", "--consolidate", "0", "--consolidate-seed", "3"],
        "--consolidate-seed seeds a consolidation",
    ),
    "dagger_push_steps_0": (["dagger", "--demos", "D", "--push-steps", "0"], "steps >= 1"),
    "dagger_push_speeds_bad": (["dagger", "--demos", "D", "--push-speeds", "fast"], "--push-speeds"),
    "dagger_consolidate_negative": (["dagger", "--demos", "D", "--consolidate", "-1"], "expected both >= 0"),
    "dagger_teacher_labels_without_noise": (
        ["dagger", "--demos", "D", "--consolidate-noise", "0", "--consolidate-labels", "teacher"],
        "--consolidate-noise is 0",
    ),
    "dagger_labeller_labels_without_noise": (
        ["dagger", "--demos", "D", "--consolidate-noise", "0", "--consolidate-labels", "labeller"],
        "labeller: labels noisy observations",
    ),
    "train_teacher_labels_without_noise": (["train", "--data", "D", "--noise-labels", "teacher"], "obs_noise > 0"),
    "train_teacher_without_its_labels": (["train", "--data", "D", "--teacher", "rl"], "only with --noise-labels"),
    "train_teacher_labels_of_mpc": (
        ["train", "--data", "D", "--obs-noise", "1", "--noise-labels", "teacher", "--teacher", "mpc"],
        "only the RL teacher",
    ),
    "study_consolidate_without_dagger": (["seed-study", "--data", "D", "--consolidate", "30"], "only with --dagger"),
    "study_teacher_without_its_labels": (["seed-study", "--data", "D", "--teacher", "rl"], "also with --noise-labels"),
    "study_consolidate_and_delay": (
        ["seed-study", "--data", "D", "--dagger", "--consolidate", "30", "--delay-stage"],
        "drop --consolidate or --delay-stage",
    ),
}


def test_dagger_and_the_seed_study_follow_the_recipe_of_the_code_a_consolidation_or_none():
    """birodiff dagger's and seed-study --dagger's defaults are DaggerConfig() (clean rounds, then the
    consolidation with teacher labels); --consolidate 0 drops it, --consolidate-noise changes its noise
    (0: clean labels too) and --consolidate-labels its labels, the push
    rounds' perturbations and speeds are both commands' options; seed-study --delay-stage starts
    from the noisy rounds of the retired recipe, without a consolidation."""
    from dataclasses import replace

    from eval.cli import build_parser
    from eval.cli.dagger import dagger_config
    from eval.cli.seed_study import study_dagger_config
    from eval.dagger import DaggerConfig
    from eval.delay_stage import first_rounds

    parser = build_parser()
    recipe = DaggerConfig()
    assert recipe.consolidate is not None and recipe.train.obs_noise == 0 and recipe.total_rounds == 5

    def dagger(*extra):
        return dagger_config(parser.parse_args(["dagger", "--demos", "d.h5", "--out", "o", *extra]))

    def study(*extra):
        return study_dagger_config(parser.parse_args(["seed-study", "--data", "d.h5", "--out", "o", *extra]))

    assert dagger() == recipe == study("--dagger")
    assert dagger("--consolidate", "0") == replace(recipe, consolidate=None) == study("--dagger", "--consolidate", "0")
    assert (recipe.consolidate.obs_noise, recipe.consolidate.noise_labels) == (1.0, "teacher")
    halved = replace(recipe, consolidate=replace(recipe.consolidate, obs_noise=0.5))
    assert dagger("--consolidate-noise", "0.5") == halved == study("--dagger", "--consolidate-noise", "0.5")
    clean = replace(recipe, consolidate=replace(recipe.consolidate, noise_labels="clean"))
    assert dagger("--consolidate-labels", "clean") == clean == study("--dagger", "--consolidate-labels", "clean")
    own = replace(recipe, consolidate=replace(recipe.consolidate, noise_labels="labeller"))
    assert dagger("--consolidate-labels", "labeller") == own == study("--dagger", "--consolidate-labels", "labeller")
    assert dagger("--consolidate-seed", "7") == replace(recipe, consolidate_seed=7)
    quiet = replace(recipe, consolidate=replace(recipe.consolidate, obs_noise=0.0, noise_labels="clean"))
    assert dagger("--consolidate-noise", "0") == quiet  # no noise: clean labels, nothing to label
    every = ("--push-perturb", "obs_noise=1,push=0.5,push_every=2,delay=0:2", "--push-speeds", "0.3,1")
    pushed = replace(recipe, push=replace(recipe.push, perturb=every[1], speeds=(0.3, 1.0)))
    assert dagger(*every) == pushed == study("--dagger", *every)
    fewer = ("--push-rounds", "1", "--push-steps", "500")
    shorter = replace(recipe, push=replace(recipe.push, rounds=1, steps_per_cell=500))
    assert dagger(*fewer) == shorter == study("--dagger", *fewer)
    from biro_model.shipped import shipped_checkpoint

    assert recipe.push.teacher == str(shipped_checkpoint("rl_push"))  # the push-recovery teacher labels them
    shipped = replace(recipe, push=replace(recipe.push, teacher=str(shipped_checkpoint("rl"))))
    assert dagger("--push-teacher", "rl") == shipped == study("--dagger", "--push-teacher", "rl")
    own = ("--push-teacher", f"rl:{PUSH_TEACHER}")
    assert dagger(*own) == replace(recipe, push=replace(recipe.push, teacher=PUSH_TEACHER)) == study("--dagger", *own)
    assert study("--dagger", "--delay-stage") == first_rounds()
    assert first_rounds().consolidate is None and first_rounds().train.obs_noise == 1
    assert study() is None


@pytest.mark.parametrize("case", sorted(MISTAKES))
def test_a_users_mistake_is_one_line_and_writes_nothing(case, tmp_path, capsys, monkeypatch):
    from biro_model.data.synthetic import synthetic_dataset

    monkeypatch.chdir(ROOT)
    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    argv, text = MISTAKES[case]
    out = tmp_path / "out"
    argv = [str(data) if a == "D" else a for a in argv] + ["--out", str(out)]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and text in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_train_resume_as_another_kind_and_an_existing_out_are_refused(tmp_path, capsys):
    from biro_model.data.synthetic import synthetic_dataset

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    out = tmp_path / "run"
    assert main(["train", "--data", str(data), "--epochs", "1", "--batch", "500", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["train", "--data", str(data), "--epochs", "1", "--out", str(out)]) == 2
    assert "--resume" in capsys.readouterr().err
    resume = ["train", "--data", str(data), "--epochs", "2", "--kind", "bc", "--resume", str(out / "latest.pt")]
    assert main([*resume, "--out", str(out)]) == 2
    assert "a diffusion run, resumed as --kind bc" in capsys.readouterr().err
    # Another dataset (other arrays): refused, one line naming both; --other-data continues on it.
    other = synthetic_dataset(tmp_path / "other.h5", 3000, "rl", 1, episode_steps=300)
    before = (out / "latest.pt").read_bytes()
    resume = ["train", "--data", str(other), "--epochs", "2", "--batch", "500", "--resume", str(out / "latest.pt")]
    assert main([*resume, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "trained on other data" in err and str(other) in err and err.count("\n") == 1, err
    assert (out / "latest.pt").read_bytes() == before  # nothing written
    assert main([*resume, "--out", str(out), "--other-data", "--json"]) == 0
    assert '"epochs": 2' in capsys.readouterr().out


def test_every_option_has_a_help_line_that_shows_its_default():
    import argparse

    from eval.cli import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    gaps = []
    for name, command in commands.choices.items():
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            no_default = action.default is None or action.default is False or action.default == ""
            shown = action.help and ("%(default)" in action.help or no_default)
            if not shown:
                gaps.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
        command.format_help()  # every %(default)s renders
    assert not gaps, gaps


def test_ctrl_c_ends_the_program_by_sigint_quietly_and_ignores_a_second_one(monkeypatch, capsys):
    """Run as the program, a caught Ctrl-C prints one line, leaves SIGINT ignored (a second one
    during shutdown is no traceback) and leaves main as the interrupt, with a hook that prints no
    traceback for it, so Python ends by SIGINT; called from Python, main returns 130 and leaves
    the handler alone."""
    import argparse
    import signal

    import eval.cli as cli

    def interrupted(args):
        raise KeyboardInterrupt

    parser = argparse.ArgumentParser()
    parser.set_defaults(run=interrupted, command="train", debug=False)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    monkeypatch.setattr(sys, "argv", ["birodiff"])
    monkeypatch.setattr(sys, "excepthook", sys.excepthook)  # restored after the test
    previous = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(KeyboardInterrupt) as raised:
            cli.main()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert "interrupted; checkpoints up to the last save are kept" in capsys.readouterr().err
        sys.excepthook(raised.type, raised.value, raised.tb)  # what the interpreter calls last
        assert capsys.readouterr().err == ""
        sys.excepthook(ValueError, ValueError("other"), None)  # any other error keeps its traceback
        assert "ValueError: other" in capsys.readouterr().err
        signal.signal(signal.SIGINT, previous)
        assert cli.main([]) == 130 and signal.getsignal(signal.SIGINT) is previous
    finally:
        signal.signal(signal.SIGINT, previous)


def test_train_net_sets_a_new_runs_sizes_and_a_continued_run_keeps_them(tmp_path, capsys):
    import numpy as np

    from biro_model.data.synthetic import synthetic_dataset
    from diffusion import checkpoint
    from diffusion.policy import DiffusionController

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    out, net = tmp_path / "run", "latent_hidden=24,latent_dim=16,denoiser_hidden=40,denoiser_layers=2"
    train = ["train", "--data", str(data), "--epochs", "1", "--batch", "500"]
    assert main([*train, "--net", net, "--horizon", "2", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    cfg = checkpoint.config_of(checkpoint.read_payload(out / "latest.pt"))
    assert (cfg.latent_hidden, cfg.latent_dim, cfg.denoiser_hidden, cfg.denoiser_layers) == (24, 16, 40, 2)
    assert (cfg.latent_layers, cfg.time_embedding, cfg.horizon) == (3, 128, 2)  # the rest as the paper's
    action = DiffusionController(str(out / "latest.pt")).act(np.zeros((2, 150), np.float32))
    assert action.shape == (2, 6) and np.isfinite(action).all()
    # Continued with its chunk flags (not its sizes): it keeps its network.
    resume = [*train[:-4], "--epochs", "2", "--batch", "500", "--resume", str(out / "latest.pt"), "--horizon", "2"]
    assert main([*resume, "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    assert checkpoint.config_of(checkpoint.read_payload(out / "latest.pt")) == cfg
    # --net with a continued or fine-tuned run, or other chunks: one line, nothing written.
    for extra, text in (
        (["--resume", str(out / "latest.pt"), "--net", "latent_dim=8"], "--net sets a new network"),
        (["--init", str(out / "latest.pt"), "--horizon", "4"], "differs in horizon 2 (asked 4)"),
    ):
        assert main([*train, *extra, "--out", str(tmp_path / "ft")]) == 2
        err = capsys.readouterr().err
        assert text in err and err.count("\n") == 1, err
        assert not (tmp_path / "ft").exists()


def test_train_noise_labels_teacher_trains_on_the_teachers_response_and_records_it(tmp_path, capsys):
    """train --obs-noise 1 --noise-labels teacher: the noisy observations are labelled by the RL
    teacher (other weights than clean labels from the same seed), and the run records which teacher."""
    import torch

    from biro_model.data.synthetic import synthetic_dataset
    from diffusion import checkpoint

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    net = "latent_hidden=24,latent_dim=16,denoiser_hidden=40,denoiser_layers=2"
    train = ["train", "--data", str(data), "--epochs", "1", "--batch", "500", "--net", net, "--obs-noise", "1"]
    train += ["--json"]
    weights = {}
    for labels in ("clean", "teacher"):
        assert main([*train, "--noise-labels", labels, "--out", str(tmp_path / labels)]) == 0
        capsys.readouterr()
        _, model, _, info, _ = checkpoint.load(tmp_path / labels / "latest.pt")
        assert info["train_config"]["noise_labels"] == labels
        weights[labels] = torch.cat([p.detach().flatten() for p in model.parameters()])
        teacher = info["noise_teacher"]
        assert teacher is None if labels == "clean" else teacher["checkpoint"] == RL
    assert not torch.allclose(weights["clean"], weights["teacher"])  # the labels are the teacher's
    shipped = tmp_path / "shipped"
    ship = ["ship", "--run", str(tmp_path / "teacher" / "latest.pt"), "--no-startup-check"]
    assert main([*ship, "--out", str(shipped)]) == 0
    assert json.loads((shipped / "manifest.json").read_text())["noise_teacher"]["checkpoint"] == RL
    # Continued with another labelling teacher it is another run: one line, nothing trained.
    other = tmp_path / "other_rl.pt"
    other.write_bytes((ROOT / RL).read_bytes())
    again = [*train, "--noise-labels", "teacher", "--continue", "--out", str(tmp_path / "teacher")]
    assert main(again) == 0 and "finished" in capsys.readouterr().out  # the same teacher: kept as it is
    assert main([*again, "--teacher", f"rl:{other}"]) == 2
    assert "noise labels by another teacher (checkpoints/rl/policy.pt)" in capsys.readouterr().err
    resume = ["train", "--data", str(data), "--epochs", "2", "--obs-noise", "1", "--noise-labels", "teacher"]
    resume += ["--teacher", f"rl:{other}", "--resume", str(tmp_path / "teacher" / "latest.pt")]
    assert main([*resume, "--out", str(tmp_path / "teacher")]) == 2
    assert "noise labels by another teacher (checkpoints/rl/policy.pt)" in capsys.readouterr().err
    # --seeds: each seed's run labelled by the teacher as the one run of that seed is.
    assert main([*train, "--noise-labels", "teacher", "--seeds", "0", "--out", str(tmp_path / "seeds")]) == 0
    capsys.readouterr()
    _, model, _, info, _ = checkpoint.load(tmp_path / "seeds" / "seed_0" / "latest.pt")
    assert info["noise_teacher"]["checkpoint"] == RL
    assert torch.equal(torch.cat([p.detach().flatten() for p in model.parameters()]), weights["teacher"])
    # seed-study --noise-labels teacher: its trainings are the same labelled runs.
    study = ["seed-study", *train[1:], "--noise-labels", "teacher", "--seeds", "0", "--terrains", "flat"]
    study += ["--speeds", "1", "--episodes", "1", "--duration", "0.5", "--out", str(tmp_path / "study")]
    assert main(study) == 0
    capsys.readouterr()
    _, model, _, info, _ = checkpoint.load(tmp_path / "study" / "seed_0" / "latest.pt")
    assert info["noise_teacher"]["checkpoint"] == RL
    assert torch.equal(torch.cat([p.detach().flatten() for p in model.parameters()]), weights["teacher"])


def test_train_continue_goes_on_after_a_kill_keeps_a_finished_run_and_names_another(tmp_path, capsys, monkeypatch):
    """Killed in its third epoch, `train --continue` goes on from the last save to the weights of an
    uninterrupted run; run again it keeps the finished run untouched; other settings are refused in
    one line naming them, or trained again over with --overwrite."""
    import json

    import torch

    from biro_model.data.synthetic import synthetic_dataset
    from diffusion import checkpoint
    from diffusion import train as training

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    recipe = ["train", "--data", str(data), "--epochs", "3", "--batch", "500", "--save-every", "1", "--continue"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert main([*recipe, "--out", str(whole), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["continued"] == "started"
    epoch = training._train_epoch

    def killed_in_the_third_epoch(run, objective, train_set, cfg, k, data):
        if k == 2:
            raise KeyboardInterrupt
        return epoch(run, objective, train_set, cfg, k, data)

    monkeypatch.setattr(training, "_train_epoch", killed_in_the_third_epoch)
    assert main([*recipe, "--out", str(killed)]) == 130
    assert "--continue" in capsys.readouterr().err and checkpoint.load(killed / "latest.pt")[3]["epoch"] == 2
    monkeypatch.undo()
    assert main([*recipe, "--out", str(killed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["continued"] == "from epoch 2"
    a, b = (checkpoint.load(run / "latest.pt")[1].state_dict() for run in (whole, killed))
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)
    stamp = (killed / "latest.pt").stat().st_mtime_ns
    assert main([*recipe, "--out", str(killed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["continued"] == "finished"
    assert (killed / "latest.pt").stat().st_mtime_ns == stamp  # nothing trained or written
    assert main([*recipe, "--lr", "5e-4", "--out", str(killed)]) == 2
    err = capsys.readouterr().err
    assert "other settings (lr 0.001)" in err and "--overwrite" in err and err.count("\n") == 1, err
    assert (killed / "latest.pt").stat().st_mtime_ns == stamp
    assert main([*recipe, "--lr", "5e-4", "--out", str(killed), "--overwrite", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["continued"] == "started"
    assert checkpoint.load(killed / "latest.pt")[3]["train_config"]["lr"] == 5e-4
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not a run")
    assert main([*recipe, "--out", str(tmp_path / "other")]) == 2
    assert "holds no run" in capsys.readouterr().err


def test_dagger_from_takes_every_option_not_given_from_the_run(tmp_path, monkeypatch, capsys):
    """--from RUN: each option left out is RUN's, read from its dagger.json (its files found from
    here), so the new run's settings are RUN's; an option given wins; the consolidation's labels follow
    a given noise and --consolidate 0 takes none of RUN's consolidation; a recorded file not found here
    is one line naming the option to give, before any work; without --from, --demos is required."""
    from dataclasses import replace

    from biro_model.atomic import write_json
    from biro_model.data.synthetic import synthetic_dataset
    from eval.cli import build_parser
    from eval.cli.dagger import dagger_config, labelling_teacher, with_run_options
    from eval.dagger_run import run_settings

    monkeypatch.chdir(tmp_path)
    synthetic_dataset(Path("demos.h5"), 600, "rl", 0, episode_steps=300)

    def parsed(*argv: str):
        args = build_parser().parse_args(["dagger", *argv])
        args.argv = ["dagger", *argv]
        if args.start_from:
            with_run_options(args)
        return args

    def settings(args) -> dict:
        return run_settings(args.student, labelling_teacher(args.teacher), args.demos, dagger_config(args))

    student = str(ROOT / DIFFUSION)  # a shipped checkpoint: recorded as checkpoints/...
    full = parsed(
        *("--student", student, "--demos", "demos.h5", "--seed", "3", "--rounds", "2", "--perturb", "obs_noise=1"),
        *("--push-speeds", "0.3,1", "--consolidate-noise", "0.5", "--consolidate-labels", "clean", "--out", "a"),
    )
    write_json(Path("run/dagger.json"), {"settings": settings(full), "done": {}, "rounds": []})
    fork = parsed("--from", "run", "--out", "b")
    assert dagger_config(fork) == dagger_config(full) and settings(fork) == settings(full)
    assert fork.demos == ["demos.h5"] and Path(fork.student).samefile(student)

    recipe = dagger_config(full)
    assert recipe.consolidate is not None
    given = parsed("--from", "run", "--seed", "4", "--consolidate-seed", "7", "--consolidate-noise", "0", "--out", "b")
    clean = replace(recipe.consolidate, obs_noise=0.0, noise_labels="clean")
    assert dagger_config(given) == replace(recipe, seed=4, consolidate_seed=7, consolidate=clean)
    assert dagger_config(parsed("--from", "run", "--consolidate", "0", "--out", "b")).consolidate is None

    elsewhere = parsed(
        *("--student", student, "--demos", "demos.h5", "--push-teacher", f"rl:{ROOT / PUSH_TEACHER}", "--out", "a")
    )
    write_json(Path("run2/dagger.json"), {"settings": settings(elsewhere), "done": {}, "rounds": []})
    capsys.readouterr()
    assert main(["dagger", "--from", "run2", "--out", "c"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("its push-teacher policy.pt is not found from here; give --push-teacher") and "\n" not in err
    assert not Path("c").exists()
    assert parsed("--from", "run2", "--push-teacher", "rl_push", "--out", "c").push_teacher == "rl_push"
    assert main(["dagger", "--out", "c"]) == 2 and "--demos" in capsys.readouterr().err
    Path("run3").mkdir()
    Path("run3/dagger.json").write_text('{"settings": {"rounds": 3}}')
    assert main(["dagger", "--from", "run3", "--out", "c"]) == 2
    assert "run3/dagger.json: not a DAgger run's record" in capsys.readouterr().err and not Path("c").exists()


def test_dagger_from_covers_every_option_of_the_command():
    """Every option of `birodiff dagger` is one --from takes from the run (``run_options``) or one it
    says it does not (``NOT_FROM_RUN``): an option added to the command without its recorded
    counterpart fails here."""
    import argparse

    from eval.cli import build_parser
    from eval.cli.dagger import NOT_FROM_RUN, run_options
    from eval.dagger import DaggerConfig
    from eval.dagger_run import run_settings

    subcommands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    options = {a.dest for a in subcommands.choices["dagger"]._actions if a.dest not in ("help", "debug")}
    settings = run_settings(DIFFUSION, RL, [], DaggerConfig())
    assert set(run_options(settings)) == options - set(NOT_FROM_RUN)
