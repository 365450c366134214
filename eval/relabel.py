"""Relabelling: a controller walks and the RL teacher labels every state it visits.

The RL teacher reads nothing but the observation, so its label on a state another controller led
to is exactly what it would do there: a DAgger round's labels (``eval/dagger.py``) and
``rl-demos --actor``'s. Each recording is a demos file of the datasets format, source kind
``rl_dagger``, with the labeller and the acting controller in its metadata. The same teacher also
labels a training's noisy observations (``noise_teacher``, ``noise_labels="teacher"``), and several
teachers those of a run they labelled together, each its own samples (``sample_labellers``,
``noise_labels="labeller"``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

from biro_model.controller import Controller
from biro_model.data.io import DatasetError, discard_partials, partial_paths
from biro_model.data.recorder import Mixing, RecordConfig, record_demos
from biro_model.provenance import code_revision, file_fingerprint
from biro_model.shipped import portable_path
from biro_model.walk_batch import WalkConfig
from diffusion.objective import NoiseTeacher, SampleLabellers
from eval.controllers import by_value, parse_controller, resolve


def noise_teacher(checkpoint: str | Path, record: dict | None = None) -> NoiseTeacher:
    """The RL teacher of ``checkpoint`` as the labeller of a training's noisy observations, recorded
    by its portable path and fingerprint (``record``: that of the original, where ``checkpoint`` is
    its copy sent by value to a worker)."""
    from rl_teacher.policy import RLController

    return NoiseTeacher(RLController(checkpoint).act, record or teacher_record(checkpoint))


def sample_labellers(checkpoints: list[str | Path], data: str | Path) -> SampleLabellers:
    """The RL teachers of ``checkpoints`` as the per-sample labeller of a training on ``data`` (the
    first answers for labels none of them gave), matched in the joint ranges ``data`` was recorded
    in (its metadata's robot.joint_lower/upper)."""
    import numpy as np

    from biro_model.data.io import DatasetReader
    from biro_model.data.schema import get_field

    with DatasetReader(data) as reader:
        lower, upper = (np.asarray(get_field(reader.metadata, f"robot.joint_{end}")) for end in ("lower", "upper"))
    return SampleLabellers(tuple(noise_teacher(c) for c in checkpoints), lower, upper)


def teacher_record(checkpoint: str | Path) -> dict:
    """What a run records of the teacher that labelled its noise: its portable path and fingerprint."""
    return {"checkpoint": portable_path(checkpoint), "file": file_fingerprint(checkpoint)}


def _sized(make: Callable[[], Controller], n: int, rate) -> Controller:
    """The recorder's factory signature (robots, rate) over a registry factory, which needs neither."""
    return make()


def relabelling(
    teacher: str, actor: str, beta: float, seed: int, carry_files: bool = False, **about
) -> tuple[Mixing, dict]:
    """A recording where the controller ``actor`` (a spec) walks and the RL teacher checkpoint
    ``teacher`` labels every state it visits from the clean observation, the teacher executing its
    own action with probability ``beta``: -> (the recorder's mixing, the dataset's source, kind
    ``rl_dagger``, with the labeller, the actor and ``about`` in it). A DAgger round's labels, and
    ``rl-demos --actor``'s. ``carry_files``: the actor's factory carries its checkpoint (Ray)."""
    _, kind, path, options = resolve(actor)
    source = {
        "kind": "rl_dagger",
        "labeller": {"kind": "rl", "checkpoint": portable_path(teacher)},
        "actor": {
            "kind": kind.checkpoint_kind or actor,
            "checkpoint": portable_path(path) if path else None,
            "beta": beta,
            **({"options": options} if options else {}),
            **about,
        },
        "code": code_revision(),
    }
    make = parse_controller(actor, seed)[1]
    return Mixing(partial(_sized, by_value(make) if carry_files else make), beta), source


def record_labels(
    teacher: str,
    record: RecordConfig,
    out: Path,
    source: dict,
    mixing: Mixing,
    walk: WalkConfig,
    progress: bool,
    log: Callable[[str], None],
) -> dict:
    """``out`` recorded while ``mixing`` acts and the RL teacher checkpoint ``teacher`` labels; ->
    the recorder's report. A killed recording continues after its last finished cell (every cell is
    seeded on its own, so the labels are the uninterrupted run's); a partial file it cannot continue
    (cut in the middle of a write, or of other settings) is started again, and none is left behind."""

    def labelling(resume: bool) -> dict:
        labeller = partial(_sized, parse_controller(f"rl:{teacher}")[1])
        return record_demos(
            labeller, record, out, source, overwrite=True, progress=progress, walk=walk, mixing=mixing, resume=resume
        )

    if partial_paths(out):
        try:
            report = labelling(resume=True)
        except DatasetError as error:
            log(f"{out}: {error}; labelling from the first cell")
            discard_partials(out)
            report = labelling(resume=False)
    else:
        report = labelling(resume=False)
    discard_partials(out)  # older ones a resumed labelling did not continue
    return report
