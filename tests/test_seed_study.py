"""The seed study of a recipe: per stage (the student, the student after DAgger) and cell, each
seed's figures and their minimum and mean over seeds; the whole study resumes."""

from __future__ import annotations

import json
import os
import re

import pytest

from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from diffusion.config import DiffusionConfig, TrainConfig
from eval.controllers import DEFAULTS
from eval.evaluate import EvalConfig
from eval.known_seed import KnownSeed, known_results, parse_known
from eval.seed_study import seed_study, seed_table

TINY = DiffusionConfig(latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16)


def _cell(controller, terrain, success, survival):
    return {
        "controller": controller,
        "terrain": terrain,
        "speed": 1.0,
        "success_rate": success,
        "survival_mean_s": survival,
    }


def test_seed_table_groups_cells_by_stage_and_seed():
    results = {
        "cells": [
            _cell("a0", "flat", 1.0, 60.0),
            _cell("a1", "flat", 0.5, 40.0),
            _cell("b0", "flat", 0.0, 10.0),
            _cell("b1", "flat", 1.0, 60.0),
            _cell("other", "flat", 0.2, 5.0),  # a controller of no stage is left out
        ],
        "sweeps": [
            {"controller": name, "sweep": "slope:deg=12..24:2", "speed": 1.0, "hardest_survived": top}
            for name, top in (("a0", 18.0), ("a1", 14.0), ("b0", None), ("b1", 24.0))
        ],
    }
    table = seed_table(results, {"student": {0: "a0", 1: "a1"}, "dagger": {0: "b0", 1: "b1"}})
    assert table["seeds"] == [0, 1] and table["stages"] == ["student", "dagger"]
    student, dagger = table["cells"]
    assert student["stage"] == "student" and student["success_per_seed"] == [1.0, 0.5]
    assert student["success_min"] == 0.5 and student["success_mean"] == 0.75
    assert student["survival_mean_min"] == 40.0 and student["survival_mean_mean"] == 50.0
    assert dagger["stage"] == "dagger" and dagger["success_per_seed"] == [0.0, 1.0] and dagger["success_min"] == 0.0
    student_sweep, dagger_sweep = table["sweeps"]
    assert student_sweep["hardest_per_seed"] == [18.0, 14.0]
    assert student_sweep["hardest_min"] == 14.0 and student_sweep["hardest_mean"] == 16.0
    # a seed that walked not even the first slope: no minimum or mean is claimed
    assert dagger_sweep["hardest_per_seed"] == [None, 24.0] and dagger_sweep["hardest_min"] is None


def _results_file(path, config: EvalConfig, cells: list[dict], sweeps: list[dict]):
    protocol = {k: v for k, v in vars(config).items()}
    path.write_text(json.dumps({"config": protocol, "cells": cells, "sweeps": sweeps}, default=vars))
    return str(path)


def test_a_known_seed_is_read_under_the_studys_protocol_or_refused(tmp_path):
    config = EvalConfig(terrains=("flat", "rough"), speeds=(1.0,), episodes=10)
    sweep = {"sweep": "slope:deg=12..24:2", "speed": 1.0, "hardest_survived": 20.0}
    cells = [_cell(name, t, 1.0, 60.0) for name in ("shipped", "shipped_dagger") for t in ("flat", "rough")]
    sweeps = [{**sweep, "controller": name} for name in ("shipped", "shipped_dagger")]
    path = _results_file(tmp_path / "table.json", config, [*cells, _cell("rl", "flat", 1.0, 60.0)], sweeps)
    known = parse_known(f"0:{path}:student=shipped,dagger=shipped_dagger")
    assert known == KnownSeed(0, path, {"student": "shipped", "dagger": "shipped_dagger"})
    labels = {"student": "diffusion:runs/a/best.pt", "dagger": "diffusion:runs/b/latest.pt?sampler=ddim&steps=10"}
    assert parse_known(f"1:{path}:student={labels['student']},dagger={labels['dagger']}").names == labels
    read = known_results(known, ("student", "dagger"), config, ("slope:deg=12..24:2",))
    assert read["names"] == {"student": "shipped (seed 0)", "dagger": "shipped_dagger (seed 0)"}
    assert sorted({c["controller"] for c in read["cells"]}) == ["shipped (seed 0)", "shipped_dagger (seed 0)"]
    assert len(read["cells"]) == 4 and [w["hardest_survived"] for w in read["sweeps"]] == [20.0, 20.0]
    # Into the table beside a studied seed: the known seed's figures under its own number.
    studied = [_cell(f"s1_{st}", t, 0.5, 30.0) for st in ("student", "dagger") for t in ("flat", "rough")]
    names = {st: {1: f"s1_{st}", 0: read["names"][st]} for st in ("student", "dagger")}
    table = seed_table({"cells": studied + read["cells"], "sweeps": []}, names)
    assert table["seeds"] == [0, 1] and table["cells"][0]["success_per_seed"] == [1.0, 0.5]  # in seed order
    mistakes = {
        "another duration": (known, EvalConfig(terrains=("flat", "rough"), speeds=(1.0,), episodes=10, duration=30)),
        "a cell it lacks": (known, EvalConfig(terrains=("flat", "steps"), speeds=(1.0,), episodes=10)),
        "a stage it lacks": (parse_known(f"0:{path}:student=shipped"), config),
        "no such controller": (parse_known(f"0:{path}:student=shipped,dagger=nobody"), config),
    }
    expected = {
        "another duration": "evaluated with duration = 60.0, the study's is 30",
        "a cell it lacks": "controller 'shipped' (student) lacks steps @ 1",
        "a stage it lacks": "expected the stages student, dagger, found student",
        "no such controller": "controller 'nobody' (dagger) lacks flat @ 1",
    }
    for case, (k, cfg) in mistakes.items():
        with pytest.raises(ConfigError, match=re.escape(expected[case])):
            known_results(k, ("student", "dagger"), cfg, ())
    with pytest.raises(ConfigError, match=re.escape("not an eval results.json")):
        known_results(parse_known(f"0:{tmp_path}/none.json:student=a,dagger=b"), ("student", "dagger"), config, ())
    for text in ("x:f.json:student=a", "0:student=a", "0:f.json:", "0:f.json:student"):
        with pytest.raises(ConfigError, match=re.escape("expected SEED:RESULTS.json")):
            parse_known(text)


@pytest.mark.slow
def test_seed_study_with_dagger_trains_labels_evaluates_and_resumes(tmp_path, tiny_dagger, monkeypatch, capsys):
    data = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    train_cfg = TrainConfig(epochs=1, batch_size=500, save_every=1)
    dagger_cfg = tiny_dagger
    eval_cfg = EvalConfig(terrains=("flat",), speeds=(1.0,), episodes=1, duration=0.5)
    out = tmp_path / "study"

    def study():
        return seed_study(
            data, out, (0, 1), train_cfg, eval_cfg, model_cfg=TINY, progress=False, dagger_cfg=dagger_cfg,
            teacher=str(DEFAULTS["rl"]), sweeps=("slope:deg=0..2:2",),
        )  # fmt: skip

    record = study()
    # Each seed's log lines go to stderr: stdout stays the command's result (`--json`'s document).
    printed = capsys.readouterr()
    assert printed.out == "" and "seed 0: round 1: labelled" in printed.err and "seed 1: round 1:" in printed.err
    for seed in (0, 1):
        folder = out / f"seed_{seed}"
        assert (folder / "done.json").exists() and (folder / "dagger" / "rounds" / "1" / "train" / "latest.pt").exists()
        assert json.loads((folder / "dagger" / "dagger.json").read_text())["settings"]["seed"] == seed
    assert [(c["stage"], len(c["success_per_seed"])) for c in record["cells"]] == [("student", 2), ("dagger", 2)]
    assert [(s["stage"], s["seed"]) for s in record["startup_check"]] == [
        ("student", 0), ("student", 1), ("dagger", 0), ("dagger", 1)
    ]  # fmt: skip
    assert len({c["controller"] for c in json.loads((out / "eval" / "results.json").read_text())["cells"]}) == 4
    assert [(r["stage"], len(r["hardest_per_seed"])) for r in record["sweeps"]] == [("student", 2), ("dagger", 2)]
    assert "| dagger | flat |" in (out / "seeds.md").read_text()
    # The same command again trains, labels and evaluates nothing: every stage is done and kept.
    stamps = {p: p.stat().st_mtime_ns for p in [*out.glob("seed_*/**/*.pt"), *out.glob("seed_*/eval_*.json")]}
    assert len([p for p in stamps if p.suffix == ".json"]) == 4
    again = study()
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps and again["cells"] == record["cells"]
    # A seed known from elsewhere (here seed 0's own evaluations under another number) joins the
    # table, read and not run: nothing is trained, labelled or evaluated again.
    names = {"student": "diffusion:" + str(out / "seed_0" / "best.pt")}
    names["dagger"] = "diffusion:" + str(out / "seed_0" / "dagger" / "rounds" / "1" / "train" / "latest.pt")
    known = KnownSeed(7, str(out / "eval" / "results.json"), names)
    joined = seed_study(
        data, out, (0, 1), train_cfg, eval_cfg, model_cfg=TINY, progress=False, dagger_cfg=dagger_cfg,
        teacher=str(DEFAULTS["rl"]), sweeps=("slope:deg=0..2:2",), known=(known,),
    )  # fmt: skip
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps and joined["seeds"] == [0, 1, 7]
    for row, before in zip(joined["cells"], record["cells"], strict=True):
        assert row["success_per_seed"] == [*before["success_per_seed"], before["success_per_seed"][0]]  # 0, 1, 7
    assert "seed 7, read from" in (out / "seeds.md").read_text()
    # A stage whose kept evaluation is gone is evaluated again, with the same figures; stopped on the
    # way (here in its sweep, after its one cell), it keeps the cells it finished.
    import eval.evaluate as evaluate_module

    (out / "seed_0" / "eval_student.json").unlink()
    walked: list[str] = []
    real = evaluate_module.run_cell

    def stopped_in_the_sweep(controller, terrain, speed, config):
        walked.append(terrain)
        if terrain.startswith("slope"):
            raise KeyboardInterrupt
        return real(controller, terrain, speed, config)

    monkeypatch.setattr(evaluate_module, "run_cell", stopped_in_the_sweep)
    with pytest.raises(KeyboardInterrupt):
        study()
    assert walked == ["flat", "slope:deg=0"] and (out / "seed_0" / "eval_student.cells.jsonl").exists()
    walked.clear()
    monkeypatch.setattr(evaluate_module, "run_cell", lambda *args: walked.append(args[1]) or real(*args))
    assert study()["cells"] == record["cells"]
    assert walked[0].startswith("slope") and "flat" not in walked  # the cell kept, the sweep run
    assert not list(out.glob("seed_*/*.cells.jsonl"))  # a finished evaluation's journal is gone


def test_seed_trainings_in_this_process_equal_worker_trainings_and_resume(tmp_path):
    import torch

    from biro_model.parallel import Backend
    from eval.seed_study import train_seeds

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=2, batch_size=500, lr_warmup_steps=2, save_every=1)
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // 2))  # as each of the two workers: the same float sums
    try:
        here = train_seeds(data, tmp_path / "here", (0, 1), cfg, model_cfg=TINY, progress=False)
    finally:
        torch.set_num_threads(threads)
    workers = train_seeds(
        data, tmp_path / "workers", (0, 1), cfg, model_cfg=TINY, backend=Backend(workers=2), progress=False
    )
    for seed in (0, 1):
        assert here[seed]["best_val_mse"] == workers[seed]["best_val_mse"]
        a = torch.load(tmp_path / "here" / f"seed_{seed}" / "best.pt", weights_only=True)["model"]
        b = torch.load(tmp_path / "workers" / f"seed_{seed}" / "best.pt", weights_only=True)["model"]
        assert all(torch.equal(a[k], b[k]) for k in a)
    # A worker's seed cut off before done.json continues from its latest.pt in place: a finished
    # latest.pt leaves nothing to train, so best.pt is not written again (a retraining would).
    best = tmp_path / "workers" / "seed_1" / "best.pt"
    stamp = best.stat().st_mtime_ns
    for seed in (0, 1):
        (tmp_path / "workers" / f"seed_{seed}" / "done.json").unlink()
    resumed = train_seeds(
        data, tmp_path / "workers", (0, 1), cfg, model_cfg=TINY, backend=Backend(workers=2), progress=False
    )
    assert best.stat().st_mtime_ns == stamp and resumed[1]["best_val_mse"] == workers[1]["best_val_mse"]
    # A seed whose training was cut off before done.json continues from its latest.pt.
    (tmp_path / "here" / "seed_1" / "done.json").unlink()
    again = train_seeds(data, tmp_path / "here", (0, 1), cfg, model_cfg=TINY, progress=False)
    assert again[1]["best_val_mse"] == here[1]["best_val_mse"] and (tmp_path / "here" / "seed_1" / "done.json").exists()


def test_seed_study_evaluates_a_consolidated_dagger_run_as_its_dagger_stage(tmp_path, tiny_dagger):
    """--dagger --consolidate: each seed's DAgger stage is its consolidation's checkpoint."""
    from dataclasses import replace

    data = synthetic_dataset(tmp_path / "demos.h5", 3000, "rl", 0, episode_steps=300)
    train_cfg = TrainConfig(epochs=1, batch_size=500, save_every=1)
    dagger_cfg = replace(tiny_dagger, consolidate=TrainConfig(epochs=1, batch_size=500, save_every=1, obs_noise=1.0))
    eval_cfg = EvalConfig(terrains=("flat",), speeds=(1.0,), episodes=1, duration=0.5)
    out = tmp_path / "study"
    record = seed_study(
        data, out, (3,), train_cfg, eval_cfg, model_cfg=TINY, progress=False, dagger_cfg=dagger_cfg,
        teacher=str(DEFAULTS["rl"]),
    )  # fmt: skip
    final = out / "seed_3" / "dagger" / "rounds" / "1" / "consolidate" / "latest.pt"
    assert record["daggers"][3]["student"] == str(final)
    evaluated = {c["controller"] for c in json.loads((out / "eval" / "results.json").read_text())["cells"]}
    assert f"diffusion:{final}" in evaluated and record["dagger"]["consolidate"]["epochs"] == 1
