"""A killed `birodiff eval` or `robustness` continues with --resume: the cells its journal holds are
kept (not run again) and the results equal an uninterrupted run's; a cell whose checkpoint or
protocol changed is run again."""

from __future__ import annotations

import json
import shutil
from functools import partial

import pytest

import eval.evaluate as evaluate_module
from eval.cell_journal import JOURNAL_NAME, CellJournal, controller_identity, task_key
from eval.cli import main

EVAL = ["eval", "--controller", "rl", "--controller", "stand", "--terrains", "flat,slope:deg=5.7", "--speeds", "0.3"]
EVAL += ["--episodes", "2", "--duration", "1.5", "--sweep", "slope:deg=12..14:2", "--workers", "1", "--json"]


@pytest.fixture
def cells_run(monkeypatch):
    """Counts the cells simulated in this process (the serial path)."""
    calls: list[tuple[str, float]] = []
    real = evaluate_module.run_cell

    def counted(controller, terrain, speed, config):
        calls.append((terrain, speed))
        return real(controller, terrain, speed, config)

    monkeypatch.setattr(evaluate_module, "run_cell", counted)
    return calls


def _results(out):
    results = json.loads((out / "results.json").read_text())
    results.pop("command")  # names --out and --resume
    return results


def test_a_killed_eval_continues_where_it_stopped_and_gives_the_same_results(tmp_path, cells_run, capsys):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert main([*EVAL, "--out", str(whole)]) == 0
    lines = (whole / JOURNAL_NAME).read_text().splitlines()
    assert len(lines) == 6  # per controller two cells and a sweep, in task order (one process)
    killed.mkdir()
    # Killed while writing its fourth line: three whole lines kept, the torn one ignored.
    (killed / JOURNAL_NAME).write_text("\n".join(lines[:3]) + "\n" + lines[3][:40])
    cells_run.clear()
    assert main([*EVAL, "--out", str(killed), "--resume"]) == 0
    assert cells_run == [("flat", 0.3), ("slope:deg=5.7", 0.3), ("slope:deg=12", 0.3)]  # stand's, which falls
    assert _results(killed) == _results(whole)
    cells_run.clear()
    assert main([*EVAL, "--out", str(killed), "--resume"]) == 0  # the lines after the torn one are whole
    assert cells_run == [] and _results(killed) == _results(whole)


def test_an_eval_of_other_episodes_in_the_same_folder_runs_again(tmp_path, cells_run):
    out = tmp_path / "eval"
    assert main([*EVAL, "--out", str(out)]) == 0
    whole = list(cells_run)
    cells_run.clear()
    other = [*EVAL, "--out", str(out), "--resume"]
    other[other.index("--episodes") + 1] = "3"
    assert main(other) == 0
    assert cells_run == whole and json.loads((out / "results.json").read_text())["config"]["episodes"] == 3


def test_a_checkpoint_changed_under_the_same_path_is_another_controller(tmp_path):
    checkpoint = tmp_path / "policy.pt"
    checkpoint.write_bytes(b"first weights")
    make = partial(print, str(checkpoint), {"sampler": "ddim"}, 0)
    before = controller_identity("diffusion:policy.pt", make)
    checkpoint.write_bytes(b"other weights")
    after = controller_identity("diffusion:policy.pt", make)
    assert before != after
    reseeded = controller_identity("diffusion:policy.pt", partial(print, str(checkpoint), {"sampler": "ddim"}, 1))
    assert reseeded != after  # the sampling seed is part of what a cell depends on
    protocol = {"episodes": 10}
    assert task_key(protocol, after, ("cell", "flat", 0.3)) != task_key(protocol, before, ("cell", "flat", 0.3))
    assert task_key(protocol, after, ("cell", "flat", 0.3)) != task_key({"episodes": 5}, after, ("cell", "flat", 0.3))


def test_a_journal_keeps_whole_lines_only(tmp_path):
    journal = CellJournal(tmp_path / JOURNAL_NAME)
    assert journal.load() == {}
    journal.append("a", [{"survival_s": 1.5}])
    journal.path.write_text(journal.path.read_text() + '{"key": "b", "out')  # a kill mid-line
    assert journal.load() == {"a": [{"survival_s": 1.5}]}
    journal.append("c", {"hardest_survived": None})
    assert journal.load() == {"a": [{"survival_s": 1.5}], "c": {"hardest_survived": None}}


def test_resume_and_overwrite_are_refused_together_and_a_full_folder_names_both(tmp_path, capsys):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "results.json").write_text("{}")
    assert main([*EVAL, "--out", str(out)]) == 2
    assert "--resume to continue its run, or --overwrite" in capsys.readouterr().err
    assert main([*EVAL, "--out", str(out), "--resume", "--overwrite"]) == 2
    assert "give one" in capsys.readouterr().err


def test_robustness_resumes_across_its_perturbations(tmp_path, cells_run):
    args = ["robustness", "--controller", "rl", "--controller", "stand", "--terrains", "flat", "--speeds", "0.3"]
    args += ["--episodes", "2", "--duration", "1.5", "--perturbations", "none,all", "--json"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert main([*args, "--out", str(whole)]) == 0
    killed.mkdir()
    lines = (whole / JOURNAL_NAME).read_text().splitlines()
    (killed / JOURNAL_NAME).write_text("\n".join(lines[:3]) + "\n")  # "none" whole, one cell of "all"
    cells_run.clear()
    assert main([*args, "--out", str(killed), "--resume"]) == 0
    assert cells_run == [("flat", 0.3)]
    assert json.loads((killed / "results.json").read_text()) == json.loads((whole / "results.json").read_text())


def test_overwrite_starts_the_journal_again(tmp_path, cells_run):
    out = tmp_path / "eval"
    assert main([*EVAL, "--out", str(out)]) == 0
    shutil.copy(out / JOURNAL_NAME, tmp_path / "before.jsonl")
    whole = list(cells_run)
    cells_run.clear()
    assert main([*EVAL, "--out", str(out), "--overwrite"]) == 0
    assert cells_run == whole  # nothing kept
    assert (out / JOURNAL_NAME).read_text() == (tmp_path / "before.jsonl").read_text()  # the same cells, once
