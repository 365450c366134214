"""``birodiff dagger``: DAgger rounds for a learned student (Ross et al. 2011).

Round r (1-based) with teacher share beta_r = beta0 * beta_decay^(r - 1):
1. record: the student walks the training cells (optionally under perturbations); at each step
   each robot executes the teacher's action with probability beta_r and the student's otherwise;
   the teacher labels every visited state from its clean observation, episodes that end in a
   fall are kept up to the fall (``rounds/r/labels.h5``, source kind ``<teacher>_dagger``, the
   acting student and beta in its metadata);
2. aggregate: the original demos and every round's labels so far, through ``merge`` with its
   alignment checks (``rounds/r/aggregate.h5``);
3. fine-tune: the previous round's student (its weights, EMA and normaliser) trained on the
   aggregate (``rounds/r/train/``); the final checkpoint is the next round's student (no
   selection on any evaluation);
4. report: the start-up check and a short closed-loop table on the training cells, under the
   round's perturbations (``rounds/r/report.json``).

The student acts (steps 1 and 4) as the controller spec ``<kind>:<checkpoint>?<student_options>``:
by default the sampler it is evaluated with by default (DDPM), or, e.g. with ``sampler=ddim&steps=10
&eta=1``, as a faster sampler will run it, so the rounds visit the states that sampler leads to.

Only the RL teacher labels: it reads nothing but the observation, so its label on a state the
student visited is exactly what it would do there. The MPC teacher cannot: its action depends on
its own gait state (stance foot, phase, planned step) built up over the episode it walked, which
a state visited by another controller does not carry.

The defaults are the shipped recipe (``make dagger``, ``diffusion_dagger``;
docs/2026-12-24-wide-recipe-shipped.md): three rounds under every perturbation of the env at once,
two push rounds, each fine-tuned on clean observations, then the consolidation.

Push rounds (``DaggerConfig.push``) follow the ``rounds``: numbered on after them, each walks the
training terrains at 0.3 m/s only, pushed every 2 s with the env's observation noise, where the
recipe's student still fell and its teacher did not (docs/2026-12-18-push-recovery.md); the
teacher share continues the same decay, and everything else (labels, aggregate, fine-tune, report)
is a round like the others. ``PushRounds.teacher`` (``--push-teacher``) has another RL teacher label
them (and act in their beta share), e.g. one trained for push recovery.

A consolidation (``DaggerConfig.consolidate``, ``--consolidate EPOCHS``) follows the last round: its
student trained on with the last aggregate under its own settings, into ``rounds/<last>/consolidate/``
(with the start-up check and the short table of the recipe's cells, ``report.json``), and the run's
final student is that one. With clean fine-tunes in the rounds and noisy observations only here, a
wider student walked rough ground at 1 m/s about as often as its teacher, with the noisy rounds'
robustness to observation noise (docs/2026-12-21-wider-latent-student.md). Its noisy observations (the env's
scale) take their recorded label plus the labelling teacher's response to the noise
(``noise_labels="teacher"``, ``diffusion/objective.py``): over three training seeds 6-16 more of 480
episodes under every perturbation at once than half the noise with clean labels
(``--consolidate-noise 0.5 --consolidate-labels clean``, the recipe until
docs/2026-12-24-teacher-labels-recipe.md). ``--consolidate-labels labeller`` takes each sample's
response from the teacher that labelled it (the push teacher's on the push rounds' labels, the
teacher's on the rest), clipped to the joint ranges as the env executes it
(``noise_labels="labeller"``). A run grown by a round consolidates again from its new last round.
It trains with the run's seed, or ``--consolidate-seed``: its seed alone moves a cell as much as
the training seed does (docs/2026-12-25-labeller-noise-labels.md).

Every artefact is written atomically; ``dagger.json`` lists the finished stages, and a run
started again with the same ``--out`` and options continues after the last finished one (a
killed labelling after its last finished cell, a killed training from its ``latest.pt``); with a
larger ``--rounds`` or ``--push-rounds`` it adds rounds (``--rounds`` no longer grows once a push
round follows it). ``--from RUN`` starts a new ``--out`` with RUN's finished rounds (hard links, no
consolidation; with other push rounds, its recipe rounds only) to go on with RUN's other settings
(`birodiff dagger --from` takes RUN's recorded options for those not given): one
command consolidates the same rounds again, e.g. with another ``--consolidate-seed``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

from biro_model.atomic import write_json
from biro_model.data.io import DatasetReader, discard_partials
from biro_model.data.recorder import RecordConfig
from biro_model.errors import ConfigError
from biro_model.log import log_line
from biro_model.perturbations import parse_perturbations
from biro_model.shipped import shipped_checkpoint
from biro_model.walk_batch import WalkConfig
from diffusion import checkpoint
from diffusion.config import TrainConfig
from diffusion.objective import NoiseLabeller
from eval.controllers import parse_controller
from eval.dagger_run import DaggerRun, run_settings
from eval.relabel import noise_teacher, record_labels, relabelling, sample_labellers
from eval.robustness import PERTURBATIONS


@dataclass(frozen=True)
class PushRounds:
    """Rounds after the recipe's: pushed at 0.3 m/s, the cells where the student still falls.

    Pushes of up to 0.5 m/s per axis every 2 s (the robustness table pushes every 5 s) with the
    env's observation noise; after the recipe's three rounds two of these took the student from
    42-43 to 53 of 60 pushed episodes in two runs (its teacher 60), and cost or gained a few
    episodes on unseen terrain (docs/2026-12-18-push-recovery.md).
    """

    rounds: int = 2  # after the recipe's three (diffusion_dagger's five)
    perturb: str = "obs_noise=1,push=0.5,push_every=2"
    speeds: tuple[float, ...] = (0.3,)
    steps_per_cell: int = 20_000  # labelled steps per cell and round
    # The RL teacher checkpoint that labels these rounds (None: the run's teacher); the recipe's
    # (DaggerConfig's) is the shipped rl_push, trained for push recovery
    teacher: str | None = None

    def __post_init__(self) -> None:
        if self.rounds < 0 or self.steps_per_cell < 1 or not self.speeds:
            raise ConfigError(
                f"dagger push rounds: expected rounds >= 0, steps >= 1 and a speed, found {self.rounds}, "
                f"{self.steps_per_cell}, {self.speeds}"
            )
        parse_perturbations(self.perturb)


@dataclass(frozen=True)
class RoundEnv:
    """Where one round walks: its speeds, labelled steps per cell and perturbations."""

    speeds: tuple[float, ...]
    steps_per_cell: int
    perturb: str
    push: bool  # a push round, after the recipe's


@dataclass(frozen=True)
class DaggerConfig:
    rounds: int = 3
    beta0: float = 0.5  # teacher share of the executed actions in round 1
    beta_decay: float = 0.5  # beta_r = beta0 * beta_decay^(r - 1)
    terrains: tuple[str, ...] = ("flat", "slope:deg=5.7", "slope:deg=10.2")  # the training cells
    speeds: tuple[float, ...] = (0.3, 1.0)
    steps_per_cell: int = 10_000  # labelled steps per cell and round
    episode_s: float = 10.0
    num_envs: int = 16
    # The rounds' env: every perturbation of the robustness table at once ("" for none).
    perturb: str = PERTURBATIONS["all"]
    # Fine-tuning on each aggregate, on clean observations (noise comes with the consolidation).
    train: TrainConfig = field(
        default_factory=lambda: TrainConfig(epochs=30, lr=3e-4, lr_warmup_steps=10, obs_noise=0.0)
    )
    report_episodes: int = 3
    report_duration: float = 20.0
    seed: int = 0
    # Rounds ``rounds + 1`` onwards, labelled by the shipped push-recovery teacher (rl_push: trained
    # pushed every 4 s; docs/2026-12-25-push-teacher-labels.md)
    push: PushRounds = field(default_factory=lambda: PushRounds(teacher=str(shipped_checkpoint("rl_push"))))
    # The controller options the student acts with in the rounds and reports ("": the defaults),
    # e.g. "sampler=ddim&steps=10&eta=1"; a spec's options as `eval --controller` takes them.
    student_options: str = ""
    # After the last round: its student trained on with the last aggregate, with noisy observations
    # (the env's scale) labelled with the teacher's response to the noise, as `birodiff train --init
    # ... --seed SEED` (None: no consolidation, the last round's student is the final one). For a
    # chunk student the teacher's response moves each chunk's first action (diffusion/objective.py).
    consolidate: TrainConfig | None = field(
        default_factory=lambda: TrainConfig(epochs=30, lr=3e-4, obs_noise=1.0, noise_labels="teacher")
    )
    consolidate_seed: int | None = None  # the consolidation's training seed (None: the run's ``seed``)

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise ConfigError(f"dagger rounds: expected >= 1, found {self.rounds}")
        if self.student_options.startswith("?"):
            raise ConfigError(f"dagger student options: expected key=value&..., found {self.student_options!r}")
        if not 0 <= self.beta0 <= 1 or not 0 <= self.beta_decay <= 1:
            raise ConfigError(f"dagger beta0, beta_decay: expected in [0, 1], found {self.beta0}, {self.beta_decay}")
        if self.report_episodes < 1 or self.report_duration <= 0:
            raise ConfigError("dagger report: expected episodes >= 1 and duration > 0")
        parse_perturbations(self.perturb)  # refuse a bad spec before any work

    def beta(self, round_: int) -> float:
        return self.beta0 * self.beta_decay ** (round_ - 1)

    @property
    def total_rounds(self) -> int:
        return self.rounds + self.push.rounds

    def final_student(self, out: str | Path) -> Path:
        """Where the run in ``out`` leaves its final student: the consolidation's, or the last round's."""
        last = Path(out) / "rounds" / str(self.total_rounds)
        return last / ("consolidate" if self.consolidate is not None else "train") / "latest.pt"

    def env(self, round_: int) -> RoundEnv:
        """Round ``round_``'s walk: the recipe's cells, or a push round's after ``rounds``."""
        if round_ <= self.rounds:
            return RoundEnv(self.speeds, self.steps_per_cell, self.perturb, push=False)
        return RoundEnv(self.push.speeds, self.push.steps_per_cell, self.push.perturb, push=True)


@dataclass(frozen=True)
class _Round:
    """One round's inputs: its number, teacher share, folder, the student it starts from, its walk."""

    number: int
    beta: float
    folder: Path
    student: str
    student_kind: str
    env: RoundEnv
    student_options: str = ""

    def acting(self, student: str | None = None) -> str:
        """The spec the student (this round's, or ``student``) acts by."""
        spec = f"{self.student_kind}:{student or self.student}"
        return f"{spec}?{self.student_options}" if self.student_options else spec


def _label(rnd: _Round, teacher: str, config: DaggerConfig, walk: WalkConfig, progress: bool, log) -> dict:
    """Stage 1: the (mixed) student walks the training cells, the teacher labels every step. A
    killed labelling continues after its last finished cell (every cell is seeded on its own, so
    the labels are the uninterrupted run's); a partial file it cannot continue is started again."""
    record = RecordConfig(
        speeds=rnd.env.speeds,
        terrains=config.terrains,
        steps_per_cell=rnd.env.steps_per_cell,
        episode_s=config.episode_s,
        num_envs=config.num_envs,
        seed=config.seed + 1000 * rnd.number,
        keep_fallen=True,
    )
    mixing, source = relabelling(
        teacher,
        rnd.acting(),
        rnd.beta,
        config.seed + rnd.number,
        round=rnd.number,
        push_round=rnd.env.push,
    )
    report = record_labels(teacher, record, rnd.folder / "labels.h5", source, mixing, walk, progress, log)
    return {"steps": report["steps"], "fallen_episodes": sum(c["fallen_episodes"] for c in report["cells"])}


def fine_tune(
    data: str | Path,
    folder: Path,
    train_cfg: TrainConfig,
    init: str,
    kind: str,
    progress: bool,
    teacher: str | None = None,
    others: tuple[str, ...] = (),
) -> dict:
    """``init``'s weights, EMA and normaliser trained on ``data`` into ``folder``: a round's fine-tune,
    a consolidation; a killed training continues from the folder's ``latest.pt``. ``teacher``: the
    RL teacher checkpoint that labels the noisy observations of ``noise_labels="teacher"``; with
    ``noise_labels="labeller"`` it and the teachers of ``others`` label their own samples' noise."""
    from diffusion.continuation import continue_training

    labeller: NoiseLabeller | None = None
    if teacher is not None and train_cfg.noise_labels == "teacher":
        labeller = noise_teacher(teacher)
    elif teacher is not None and train_cfg.noise_labels == "labeller":
        labeller = sample_labellers([teacher, *(o for o in others if o != teacher)], data)
    return continue_training(data, folder, train_cfg, kind=kind, init=init, progress=progress, teacher=labeller)


def _fine_tune(rnd: _Round, config: DaggerConfig, teacher: str, progress: bool) -> dict:
    """Stage 3: the round's student trained on the aggregate."""
    train_cfg = replace(config.train, seed=config.seed + rnd.number)
    return fine_tune(
        rnd.folder / "aggregate.h5", rnd.folder / "train", train_cfg, rnd.student, rnd.student_kind, progress, teacher
    )


def _report(rnd: _Round, student: str, config: DaggerConfig, walk: WalkConfig) -> dict:
    """Stage 4: the start-up check and a short table on the training cells, under the perturbations."""
    from eval.evaluate import EvalConfig, cell_metrics, run_cell
    from eval.startup import startup_check

    make = parse_controller(rnd.acting(student), config.seed)[1]
    startup = startup_check(make)
    protocol = replace(
        EvalConfig(),
        episodes=config.report_episodes,
        duration=config.report_duration,
        seed=config.seed,
        perturb=walk.perturb,
    )
    cells = [
        {"terrain": t, "speed": v, **cell_metrics(run_cell(make(), t, v, protocol))}
        for t in config.terrains
        for v in rnd.env.speeds
    ]
    return {
        "round": rnd.number,
        "push_round": rnd.env.push,
        "beta": rnd.beta,
        "student": student,
        "startup_check": startup,
        "cells": cells,
    }


def _log_report(report: dict, log) -> None:
    from eval.startup import describe

    log(f"round {report['round']}: {describe(report['startup_check'])}")
    for c in report["cells"]:
        speed = "n/a" if c["speed_mean"] is None else f"{c['speed_mean']:.2f} m/s"
        log(
            f"  {c['terrain']} @ {c['speed']:g} m/s: {c['success_rate']:.0%} walked, "
            f"mean {c['survival_mean_s']:.1f} s, speed {speed}"
        )


def dagger(
    student: str,
    teacher: str,
    demos: list[str],
    out: str | Path,
    config: DaggerConfig | None = None,
    progress: bool = True,
    log=log_line,
    start_from: str | Path | None = None,
) -> dict:
    """Run (or continue) the rounds; -> the summary (also in ``out``/dagger.json). ``start_from``: a run
    folder whose finished rounds a new ``out`` starts with (``--from``, ``DaggerRun``)."""
    from biro_model.data.merge import merge_datasets

    config = config or DaggerConfig()
    push_teacher = config.push.teacher or teacher
    for path in [student, teacher, push_teacher, *demos]:
        if not Path(path).is_file():
            raise ConfigError(f"{path}: no such file")
    for path in demos:
        DatasetReader(path).close()  # a bad dataset fails here, before any work
    student_kind = checkpoint.load(student)[0]  # diffusion, or the BC baseline
    if config.student_options:  # a bad option fails here, before any work
        parse_controller(f"{student_kind}:{student}?{config.student_options}", config.seed)
    out = Path(out)
    start = None if start_from is None else Path(start_from)
    run = DaggerRun(out, run_settings(student, teacher, demos, config), start)
    current = str(student)
    labels: list[str] = []
    for r in range(1, config.total_rounds + 1):
        rnd = _Round(
            r, config.beta(r), out / "rounds" / str(r), current, student_kind, config.env(r), config.student_options
        )
        walk = WalkConfig(perturb=parse_perturbations(rnd.env.perturb))
        if not run.done(f"{r}/labels"):
            labelled = _label(rnd, push_teacher if rnd.env.push else teacher, config, walk, progress, log)
            run.finish(f"{r}/labels", labelled)
            log(
                f"{'push ' * rnd.env.push}round {r}: labelled {labelled['steps']} steps (beta {rnd.beta:.3g}, "
                f"{labelled['fallen_episodes']} fallen episodes kept)"
            )
        labels.append(str(rnd.folder / "labels.h5"))
        if not run.done(f"{r}/aggregate"):
            discard_partials(rnd.folder / "aggregate.h5")  # a killed merge's
            merged = merge_datasets([*demos, *labels], rnd.folder / "aggregate.h5", overwrite=True)
            run.finish(f"{r}/aggregate", {"episodes": merged.episodes, "steps": merged.steps})
            log(f"round {r}: aggregate of {merged.steps} steps")
        if not run.done(f"{r}/train"):
            run.finish(f"{r}/train", _fine_tune(rnd, config, teacher, progress))
        current = str(rnd.folder / "train" / "latest.pt")
        if not run.done(f"{r}/report"):
            report = _report(rnd, current, config, walk)
            write_json(rnd.folder / "report.json", report)
            run.state["rounds"].append(report)
            run.finish(f"{r}/report", True)
            _log_report(report, log)
    summary = {"out_dir": str(out), "student": current, "rounds": run.state["rounds"]}
    if config.consolidate is not None:
        summary["consolidation"] = _consolidation(run, rnd, config, teacher, progress, log)  # rnd: the last
        summary["student"] = str(config.final_student(out))
    return summary


def _consolidation(run: DaggerRun, last: _Round, config: DaggerConfig, teacher: str, progress: bool, log) -> dict:
    """The consolidation stages after the last round: train, then the report on the recipe's cells
    under the recipe's perturbations (both speeds, where a push round's report has its own)."""
    r = last.number
    folder = last.folder / "consolidate"
    if not run.done(f"{r}/consolidate"):
        assert config.consolidate is not None
        seed = config.seed if config.consolidate_seed is None else config.consolidate_seed
        train_cfg = replace(config.consolidate, seed=seed)  # as `birodiff train --init ... --seed SEED`
        student = str(last.folder / "train" / "latest.pt")
        aggregate = last.folder / "aggregate.h5"
        others = (config.push.teacher,) if config.push.teacher and config.push.rounds else ()
        summary = fine_tune(aggregate, folder, train_cfg, student, last.student_kind, progress, teacher, others)
        run.finish(f"{r}/consolidate", summary)
    if not run.done(f"{r}/consolidate_report"):
        recipe = replace(last, env=config.env(1))
        walk = WalkConfig(perturb=parse_perturbations(recipe.env.perturb))
        report = {**_report(recipe, str(folder / "latest.pt"), config, walk), "consolidation": True}
        report = json.loads(json.dumps(report))  # as read back by a continued run
        write_json(folder / "report.json", report)
        run.finish(f"{r}/consolidate_report", report)
        _log_report({**report, "round": f"{r}, consolidated"}, log)
    return run.state["done"][f"{r}/consolidate_report"]
