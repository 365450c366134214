"""The Makefile's long jobs, run with a recording `birodiff` in place of the real one: every command
line they would run parses with the real command line's parser, terrain, perturbation and controller
specs included. A typo in `make chunks`' last step would otherwise surface hours into the study."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from eval.cli import build_parser
from eval.cli.common import specs

ROOT = Path(__file__).resolve().parents[1]
TARGETS = (
    "demo",
    "data",
    "checkpoints",
    "teacher",
    "push-teacher",
    "dagger",
    "seed-study",
    "seed-robustness",
    "table",
    "gifs",
    "chunks",
)

DEMO_COMMANDS = ("rl-demos", "mpc-demos", "merge")  # make data's three commands

# Writes its arguments as one JSON line to $BIRODIFF_CALLS, and nothing else; fails (as a killed job
# would) on the command named by $BIRODIFF_FAIL_ON.
RECORDER = """#!{python}
import json, os, sys
with open(os.environ["BIRODIFF_CALLS"], "a") as f:
    f.write(json.dumps(sys.argv[1:]) + "\\n")
sys.exit(1 if sys.argv[1] == os.environ.get("BIRODIFF_FAIL_ON") else 0)
"""


def _recorded_calls(
    target: str, tmp_path: Path, demos_mtime: float | None = None, fail_on: str | None = None, extra=()
) -> list[list[str]]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    recorder = bin_dir / "birodiff"
    recorder.write_text(RECORDER.format(python=sys.executable))
    recorder.chmod(0o755)
    stamp = tmp_path / "installed"
    stamp.touch()  # newer than pyproject.toml: no install step
    calls = tmp_path / f"{target}.jsonl"
    runs = {name: tmp_path / "runs" / name for name in ("data", "train", "chunks", "teacher", "table", "demo")}
    for folder in runs.values():
        folder.mkdir(parents=True, exist_ok=True)
    if demos_mtime is not None:  # merged demos already there, of that age
        merged = runs["data"] / "merged.h5"
        merged.touch()
        os.utime(merged, (demos_mtime, demos_mtime))
    variables = [
        f"BIN={bin_dir}",
        f"STAMP={stamp}",
        f"DATA={runs['data']}",
        f"RUNS={runs['train']}",
        f"CHUNK_RUNS={runs['chunks']}",
        f"TEACHER_RUN={runs['teacher']}",
        f"OUT={runs['demo']}",
        *extra,
    ]
    env = {**os.environ, "BIRODIFF_CALLS": str(calls), "BIRODIFF_FAIL_ON": fail_on or ""}
    done = subprocess.run(["make", "-s", target, *variables], cwd=ROOT, env=env, capture_output=True)
    assert (done.returncode != 0) == (fail_on is not None), done.stderr.decode()
    return [json.loads(line) for line in calls.read_text().splitlines()]


def _check_specs(args) -> None:
    from biro_model.perturbations import parse_perturbations
    from biro_model.terrain_spec import parse_terrain
    from eval.controllers import REGISTRY, _options, resolve
    from eval.evaluate import TERRAIN_SETS, parse_sweep

    terrains = getattr(args, "terrains", None)
    if isinstance(terrains, str) and terrains not in TERRAIN_SETS:
        for spec in specs(terrains):
            parse_terrain(spec)
    sweeps = getattr(args, "sweep", None) or []
    for text in [sweeps] if isinstance(sweeps, str) else sweeps:
        parse_sweep(text)
    if getattr(args, "command", None) == "robustness" and args.perturbations:
        from eval.robustness import RobustnessConfig

        RobustnessConfig(perturbations=tuple(args.perturbations.split(",")))  # an unknown row is refused
    for name in ("perturb", "push_perturb"):
        if isinstance(getattr(args, name, None), str):
            parse_perturbations(getattr(args, name))
    for spec in getattr(args, "controller", None) or []:
        head, _, query = spec.partition("?")
        name, _, path = head.partition(":")
        assert name in REGISTRY, spec
        if path:
            _options(spec, REGISTRY[name], query)  # the run's own checkpoint does not exist yet
        else:
            resolve(spec)  # a shipped controller: checked whole


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("target", TARGETS)
def test_every_command_a_make_target_runs_parses(target, tmp_path):
    calls = _recorded_calls(target, tmp_path)
    assert calls, f"make {target} ran no birodiff command"
    parser = build_parser()
    for argv in calls:
        args = parser.parse_args(argv)  # an unknown flag or a bad value exits here
        _check_specs(args)
    if target == "chunks":  # the shell loop: one seed study per (H, k), the recipe only for DAGGER_CHUNKS
        studies = [parser.parse_args(argv) for argv in calls if argv[0] == "seed-study"]
        assert [(a.horizon, a.execute, a.dagger) for a in studies] == [(4, 2, True), (8, 4, False), (16, 8, False)]
        assert not studies[0].delay_stage and studies[0].push_rounds is None  # birodiff dagger's recipe


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("target", ["checkpoints", "dagger", "seed-study", "chunks"])
def test_long_jobs_make_the_demos_only_when_missing_or_older_than_the_teacher(target, tmp_path):
    teacher = (ROOT / "checkpoints" / "rl" / "policy.pt").stat().st_mtime

    def demo_commands(demos_mtime):
        run = tmp_path / f"{demos_mtime}"
        run.mkdir()
        return [argv[0] for argv in _recorded_calls(target, run, demos_mtime) if argv[0] in DEMO_COMMANDS]

    assert demo_commands(None) == list(DEMO_COMMANDS)  # missing: made, as `make data`
    assert demo_commands(teacher - 60) == list(DEMO_COMMANDS)  # recorded by an older teacher: made again
    assert demo_commands(teacher + 60) == []  # newer than the teacher: used as it is


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_a_make_data_stopped_before_its_merge_leaves_no_merged_file(tmp_path):
    """New rl.h5 beside the previous merge would look current to the long jobs: the merge goes first."""
    calls = _recorded_calls("data", tmp_path, demos_mtime=1.0, fail_on="mpc-demos")
    assert [argv[0] for argv in calls] == ["rl-demos", "mpc-demos"]
    assert not (tmp_path / "runs" / "data" / "merged.h5").exists()


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("teacher", [None, "runs/teacher_s1/pack/policy.pt"])
def test_make_data_records_the_rl_teacher_asked_and_starts_the_mpc_on_its_demos_foot(teacher, tmp_path):
    extra = [f"RL_TEACHER={teacher}"] if teacher else []
    parser = build_parser()
    calls = {argv[0]: parser.parse_args(argv) for argv in _recorded_calls("data", tmp_path, extra=extra)}
    assert calls["rl-demos"].checkpoint == teacher  # None: the shipped teacher
    assert calls["mpc-demos"].first_swing_of == calls["rl-demos"].out  # the foot those demos lift first
    assert calls["mpc-demos"].first_swing is None


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize(
    ("extra", "net"),
    [
        ((), "latent_hidden=128,latent_dim=128"),  # the shipped recipe: the wider latent
        (("NET=",), ""),  # the paper's sizes
        (("NET=latent_hidden=64",), "latent_hidden=64"),
    ],
)
def test_make_checkpoints_trains_the_diffusion_students_with_the_network_asked(extra, net, tmp_path):
    parser = build_parser()
    trainings = [
        parser.parse_args(a) for a in _recorded_calls("checkpoints", tmp_path, 1e12, extra=extra) if a[0] == "train"
    ]
    assert [a.kind for a in trainings] == ["diffusion"] * 3 + ["bc"]
    assert [a.net for a in trainings] == [net] * 3 + [""]  # the BC baseline keeps its own network
    studies = [parser.parse_args(a) for a in _recorded_calls("seed-study", tmp_path, 1e12, extra=extra)]
    assert [a.net for a in studies] == [net]  # the study trains the shipped students' network


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_dagger_runs_birodiff_daggers_recipe_from_the_shipped_student_and_ships_its_final_one(tmp_path):
    """make dagger: one `birodiff dagger` with its defaults (the DaggerConfig() of the code) from the
    shipped merged-data student (STUDENT= another), whose final student (the consolidation's) is
    shipped as diffusion_dagger; it trains nothing else."""
    from eval.cli.dagger import dagger_config
    from eval.dagger import DaggerConfig

    parser = build_parser()
    calls = _recorded_calls("dagger", tmp_path, 1e12, extra=["SEED=3"])
    assert not [a for a in calls if a[0] == "train"]
    dagger_args = next(parser.parse_args(a) for a in calls if a[0] == "dagger")
    assert dagger_config(dagger_args) == replace(DaggerConfig(), seed=3)
    assert dagger_args.student == "checkpoints/diffusion_merged/policy.pt"
    (tmp_path / "other").mkdir()
    other = _recorded_calls("dagger", tmp_path / "other", 1e12, extra=["STUDENT=runs/x/best.pt"])
    assert next(parser.parse_args(a) for a in other if a[0] == "dagger").student == "runs/x/best.pt"
    shipped = next(a for a in calls if a[0] == "ship")
    final = DaggerConfig().final_student(dagger_args.out)
    assert final.parts[-2] == "consolidate"
    assert shipped[shipped.index("--run") + 1] == str(final)
    assert shipped[shipped.index("--out") + 1] == "checkpoints/diffusion_dagger"


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_push_teacher_trains_the_teachers_recipe_pushed_every_4_s_and_ships_it_as_rl_push(tmp_path):
    """make push-teacher: make teacher's rl-train with pushes every 4 s, shipped as checkpoints/rl_push
    (the default labeller of birodiff dagger's push rounds) with the command that rebuilds it."""
    from biro_model.shipped import shipped_checkpoint
    from eval.dagger import DaggerConfig

    parser = build_parser()
    calls = _recorded_calls("push-teacher", tmp_path, extra=["PUSH_TEACHER_RUN=runs/p"])
    trained = parser.parse_args(calls[0])
    teacher = parser.parse_args(_recorded_calls("teacher", tmp_path)[0])
    assert trained.randomisation == "push_every=4" and teacher.randomisation != trained.randomisation
    assert {k: v for k, v in vars(trained).items() if k not in ("randomisation", "out")} == {
        k: v for k, v in vars(teacher).items() if k not in ("randomisation", "out")
    }
    ship = calls[1]
    assert ship[ship.index("--run") + 1] == "runs/p/latest.pt"
    assert ship[ship.index("--out") + 1] == "checkpoints/rl_push"
    assert "make push-teacher (birodiff rl-train" in ship[ship.index("--command-line") + 1]
    assert DaggerConfig().push.teacher == str(shipped_checkpoint("rl_push"))
