"""The state of one ``birodiff dagger`` run folder: which stages are done, and whether the settings
given now continue that run or make another (``dagger.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from biro_model.atomic import write_json
from biro_model.errors import ConfigError
from diffusion.config import recorded_train_settings

PATH_SETTINGS = ("student", "teacher", "demos")  # recorded for the reader; compared by ``inputs``


class DaggerRun:
    """The state of one run folder: which stages are done, read from and written to dagger.json."""

    def __init__(self, out: Path, settings: dict):
        self.out, self.path = out, out / "dagger.json"
        if self.path.exists():
            state = json.loads(self.path.read_text())
            # More rounds continue the same run; any other setting makes it another run. The input
            # files are compared by content (``inputs``), so the same files given by another path
            # (another working directory, a copied folder) continue it too.
            by_content = "inputs" in state["settings"]  # older runs recorded the paths only
            ignored = {"rounds", *(PATH_SETTINGS if by_content else ("inputs",))}
            before_push = state["settings"].setdefault("push", {**settings["push"], "rounds": 0})  # older runs: none
            before_push.setdefault("teacher", None)  # older runs: the run's teacher labels the push rounds
            state["settings"].setdefault("student_options", "")  # older runs acted with the defaults
            state["settings"].setdefault("consolidate", None)  # older runs: none
            for key in ("train", "consolidate"):  # settings an older run does not record: their defaults
                if isinstance(state["settings"][key], dict):
                    state["settings"][key] = recorded_train_settings(state["settings"][key])
            ignored.add("push")
            # A consolidation may be added or changed until one is done; a done one is part of the run.
            if not any(stage.endswith("/consolidate") for stage in state["done"]):
                ignored.add("consolidate")
            changed = sorted(k for k in settings if k not in ignored and state["settings"].get(k) != settings[k])
            # A run without push rounds has not used its push settings: any may follow it.
            # (the push teacher by content, in ``inputs``, as the teacher)
            unwalked = {"rounds": 0, "teacher": None}
            if before_push["rounds"] and {**before_push, **unwalked} != {**settings["push"], **unwalked}:
                changed.append("push")
            self._check_rounds(state, settings)
            if "inputs" in changed:  # name the file whose content differs
                before = state["settings"]["inputs"]
                changed.remove("inputs")
                changed += [f"the {k} file's content" for k in PATH_SETTINGS if before.get(k) != settings["inputs"][k]]
                if before_push["rounds"] and before.get("push_teacher") != settings["inputs"].get("push_teacher"):
                    changed.append("the push teacher file's content")
            if changed:
                raise ConfigError(
                    f"{self.path}: a DAgger run with other settings ({', '.join(changed)}); choose another --out"
                )
            state["settings"]["rounds"] = settings["rounds"]
            state["settings"]["push"].update(rounds=settings["push"]["rounds"], teacher=settings["push"]["teacher"])
            state["settings"]["consolidate"] = settings["consolidate"]
            state["settings"].update({k: settings[k] for k in (*PATH_SETTINGS, "inputs")})  # as now given
            self.state = state
        else:
            self.state = {"settings": settings, "done": {}, "rounds": []}

    def _check_rounds(self, state: dict, settings: dict) -> None:
        """The recipe's rounds may grow only while no push round has been walked after them."""
        before = state["settings"]["rounds"]
        walked = {int(stage.split("/")[0]) for stage in state["done"]}
        if settings["rounds"] != before and any(r > before for r in walked) and state["settings"]["push"]["rounds"]:
            raise ConfigError(
                f"{self.path}: push rounds already follow round {before}; --rounds {settings['rounds']} "
                f"would renumber them (expected --rounds {before}, or choose another --out)"
            )

    def done(self, stage: str) -> bool:
        return stage in self.state["done"]

    def finish(self, stage: str, value) -> None:
        self.state["done"][stage] = value
        write_json(self.path, self.state)
