"""The state of one ``birodiff dagger`` run folder: which stages are done, and whether the settings
given now continue that run or make another (``dagger.json``); a new run folder started from the
rounds of another (``--from``)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from biro_model.atomic import atomic_dir, write_json
from biro_model.errors import ConfigError
from biro_model.shipped import portable_path
from diffusion.config import recorded_train_settings

if TYPE_CHECKING:
    from eval.dagger import DaggerConfig

PATH_SETTINGS = ("student", "teacher", "demos")  # recorded for the reader; compared by ``inputs``
ROUND_STAGES = ("labels", "aggregate", "train", "report")  # a round's stages, in order
CONSOLIDATION_STAGES = ("consolidate", "consolidate_report")  # after the last round
_IN_A_ROUND = re.compile(r"^(?:.*/)?(rounds/\d+/.+)$")  # a path recorded inside a run's rounds


def run_settings(student: str, teacher: str, demos: list[str], config: DaggerConfig) -> dict:
    """What a run records of its inputs and ``config`` in dagger.json, as read back
    (tuples as lists): the files by portable path, for the reader, and by content (``inputs``), which
    is what is compared; the demos by their arrays (`make data` run again writes the same arrays with
    new timestamps)."""
    from dataclasses import asdict

    from biro_model.data.io import DatasetReader
    from biro_model.provenance import file_fingerprint

    digests = []
    for path in demos:
        with DatasetReader(path) as reader:
            digests.append(reader.arrays_digest())
    inputs = {"student": file_fingerprint(student), "teacher": file_fingerprint(teacher), "demos": digests}
    settings = {
        "student": portable_path(student),
        "teacher": portable_path(teacher),
        "demos": [portable_path(d) for d in demos],
        "inputs": inputs,
        **asdict(config),
    }
    if config.push.teacher:  # by content, as the teacher; older runs have no push teacher of their own
        inputs["push_teacher"] = file_fingerprint(config.push.teacher)
        settings["push"]["teacher"] = portable_path(config.push.teacher)
    return json.loads(json.dumps(settings))


class DaggerRun:
    """The state of one run folder: which stages are done, read from and written to dagger.json.

    ``start_from``: a new folder ``out`` begins with a copy of that run's finished rounds (its
    consolidation left out), when the settings given now would continue that run: e.g. the same
    rounds consolidated with another seed or other settings, or grown by more rounds. A folder
    already started (its dagger.json written) simply continues."""

    def __init__(self, out: Path, settings: dict, start_from: Path | None = None):
        self.out, self.path = out, out / "dagger.json"
        if start_from is not None and not self.path.exists():
            state, rounds = _forked_state(start_from, out, settings)
            advice = (
                "--from continues its rounds with its settings (the consolidation's and the push rounds' may differ)"
            )
            self.state = self._continued(state, settings, start_from / "dagger.json", advice)
            _copy_rounds(start_from, out, rounds, self.state)
        elif self.path.exists():
            self.state = self._continued(json.loads(self.path.read_text()), settings, self.path, "choose another --out")
        else:
            self.state = {"settings": settings, "done": {}, "rounds": []}

    def _continued(self, state: dict, settings: dict, where: Path, advice: str) -> dict:
        """``state`` continued with ``settings``, or a one-line error naming ``where``, what differs and
        what to do (``advice``)."""
        # More rounds continue the same run; any other setting makes it another run. The input
        # files are compared by content (``inputs``), so the same files given by another path
        # (another working directory, a copied folder) continue it too.
        by_content = "inputs" in state["settings"]  # older runs recorded the paths only
        ignored = {"rounds", *(PATH_SETTINGS if by_content else ("inputs",))}
        before_push = state["settings"].setdefault("push", {**settings["push"], "rounds": 0})  # older runs: none
        before_push.setdefault("teacher", None)  # older runs: the run's teacher labels the push rounds
        state["settings"].setdefault("student_options", "")  # older runs acted with the defaults
        state["settings"].setdefault("consolidate", None)  # older runs: none
        state["settings"].setdefault("consolidate_seed", None)  # older runs: the run's seed
        for key in ("train", "consolidate"):  # settings an older run does not record: their defaults
            if isinstance(state["settings"][key], dict):
                state["settings"][key] = recorded_train_settings(state["settings"][key])
        ignored.add("push")
        # A consolidation may be added or changed until one is done; a done one is part of the run.
        if not any(stage.endswith("/consolidate") for stage in state["done"]):
            ignored.update(("consolidate", "consolidate_seed"))
        changed = sorted(k for k in settings if k not in ignored and state["settings"].get(k) != settings[k])
        # A run without push rounds has not used its push settings: any may follow it.
        if before_push["rounds"] and not _same_push_walk(before_push, settings["push"]):
            changed.append("push")
        self._check_rounds(state, settings, where)
        if "inputs" in changed:  # name the file whose content differs
            before = state["settings"]["inputs"]
            changed.remove("inputs")
            changed += [f"the {k} file's content" for k in PATH_SETTINGS if before.get(k) != settings["inputs"][k]]
            if before_push["rounds"] and before.get("push_teacher") != settings["inputs"].get("push_teacher"):
                changed.append("the push teacher file's content")
        if changed:
            raise ConfigError(f"{where}: a DAgger run with other settings ({', '.join(changed)}); {advice}")
        state["settings"]["rounds"] = settings["rounds"]
        if before_push["rounds"]:  # the push rounds walked keep their settings
            state["settings"]["push"].update(rounds=settings["push"]["rounds"], teacher=settings["push"]["teacher"])
        else:  # none walked yet: those now given are the run's
            state["settings"]["push"] = settings["push"]
        state["settings"].update({k: settings[k] for k in ("consolidate", "consolidate_seed")})
        state["settings"].update({k: settings[k] for k in (*PATH_SETTINGS, "inputs")})  # as now given
        return state

    def _check_rounds(self, state: dict, settings: dict, where: Path) -> None:
        """The recipe's rounds may grow only while no push round has been walked after them."""
        before = state["settings"]["rounds"]
        walked = {int(stage.split("/")[0]) for stage in state["done"]}
        if settings["rounds"] != before and any(r > before for r in walked) and state["settings"]["push"]["rounds"]:
            raise ConfigError(
                f"{where}: push rounds already follow round {before}; --rounds {settings['rounds']} "
                f"would renumber them (expected --rounds {before}, or choose another --out)"
            )

    def done(self, stage: str) -> bool:
        return stage in self.state["done"]

    def finish(self, stage: str, value) -> None:
        self.state["done"][stage] = value
        write_json(self.path, self.state)


def _same_push_walk(before: dict, now: dict) -> bool:
    """Whether two push-round settings walk the same rounds, their count aside (and their teacher,
    compared by content in ``inputs``, as the run's teacher)."""
    unwalked = {"rounds": 0, "teacher": None}
    return {**before, **unwalked} == {**now, **unwalked}


def _forked_state(source: Path, out: Path, settings: dict) -> tuple[dict, int]:
    """``source``'s state, as the start of a new run in ``out`` with ``settings``: its rounds up to the
    last one whose stages are all done (their recorded paths moved into ``out``), no consolidation;
    only the recipe's rounds where ``settings`` walks other push rounds; -> (state, rounds)."""
    path = source / "dagger.json"
    if not path.is_file():
        raise ConfigError(f"--from {source}: not a DAgger run folder (no dagger.json)")
    if out.resolve() == source.resolve():
        raise ConfigError(f"--from {source}: the same folder as --out; give a new --out")
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out}: a folder with files but no dagger.json; --from starts a new folder")
    state = json.loads(path.read_text())
    rounds = 0
    while all(f"{rounds + 1}/{stage}" in state["done"] for stage in ROUND_STAGES):
        rounds += 1
    push = state["settings"].get("push")
    other_teacher = state["settings"].get("inputs", {}).get("push_teacher") != settings["inputs"].get("push_teacher")
    if push is not None and (not _same_push_walk(push, settings["push"]) or other_teacher):
        rounds = min(rounds, state["settings"]["rounds"])  # the push rounds differ: none of them is shared
        state["settings"]["push"] = {**push, "rounds": 0}
    done = {}
    for stage, value in state["done"].items():
        number, name = stage.split("/")
        if int(number) <= rounds and name in ROUND_STAGES:
            done[stage] = _moved(value, out)
    reports = [_moved(report, out) for report in state["rounds"] if report["round"] <= rounds]
    return {**state, "done": done, "rounds": reports, "from": portable_path(source)}, rounds


def _moved(value, out: Path):
    """A recorded value with each path inside a run's rounds (``.../rounds/<r>/...``) moved into ``out``."""
    if isinstance(value, dict):
        return {k: _moved(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [_moved(v, out) for v in value]
    if isinstance(value, str) and (inside := _IN_A_ROUND.match(value)):
        return str(out / inside.group(1))
    return value


def _copy_rounds(source: Path, out: Path, rounds: int, state: dict) -> None:
    """Rounds 1..``rounds`` of ``source`` and ``state``'s dagger.json into ``out``, all at once (a
    killed copy leaves no folder). Files are hard links where the file system allows: every artefact
    of a run is written aside and renamed into place, so neither run ever changes the other's files."""

    def link_or_copy(src: str, dst: str) -> None:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    if out.exists():
        out.rmdir()  # empty (checked by _forked_state)
    with atomic_dir(out) as tmp:
        for r in range(1, rounds + 1):
            shutil.copytree(
                source / "rounds" / str(r),
                tmp / "rounds" / str(r),
                ignore=shutil.ignore_patterns(*CONSOLIDATION_STAGES, ".*"),
                copy_function=link_or_copy,
            )
        write_json(tmp / "dagger.json", state)
