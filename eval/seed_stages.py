"""A seed's stages in a seed study: where each stage's checkpoint lies in the study folder, and the
task that takes a trained student through the recipe's later stages (``birodiff dagger``'s rounds,
then the delay stage), one seed after another or several side by side."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from biro_model.log import log_line
from biro_model.parallel import Backend, run_tasks, threads_per_worker
from biro_model.shipped import portable_record
from diffusion import checkpoint
from eval.dagger import DaggerConfig
from eval.delay_stage import DelayStage, consolidated


@dataclass(frozen=True)
class RecipeSeed:
    """The task function: one seed's DAgger rounds from its student, then its delay stage, into
    ``out/seed_<s>/dagger/`` and ``delay/`` (each resumed as ``birodiff dagger`` resumes), in this
    process or a local worker process (which shares this filesystem). ``threads``: torch's in a worker."""

    out: str
    data: str
    teacher: str
    dagger: DaggerConfig
    delay: DelayStage | None
    threads: int = 0
    progress: bool = True

    def __call__(self, seed: int) -> dict:
        import torch

        from eval.dagger import dagger
        from eval.delay_stage import run_delay_stage

        if self.threads:
            torch.set_num_threads(self.threads)
        folder = Path(self.out) / f"seed_{seed}"

        def log(*parts) -> None:  # the seeds' lines interleave when they run side by side
            log_line(f"seed {seed}:", *parts)

        student = str(dagger_start(folder))
        config = replace(self.dagger, seed=seed)
        rounds = dagger(student, self.teacher, [self.data], folder / "dagger", config, self.progress, log)
        delayed = None
        if self.delay is not None:
            first, total, into = folder / "dagger", config.total_rounds, folder / "delay"
            delayed = run_delay_stage(first, total, self.teacher, into, self.delay, seed, self.progress, log)
        return {"seed": seed, "dagger": rounds, "delay": delayed}


def recipe_stages(out: Path, data: str, teacher: str, dagger_cfg, delay, seeds, backend, progress) -> tuple:
    """Every seed's DAgger rounds (and delay stage): one seed after another in this process, or the
    seeds side by side in local worker processes with ``--workers`` > 1 (torch's threads shared out
    among them). On Ray they run here, one after another: a DAgger run writes its rounds into the
    study folder, which Ray's workers need not share. -> ({seed: DAgger summary}, {seed: delay summary})."""
    backend = backend or Backend()
    side_by_side = backend.ray is None and backend.workers > 1 and len(seeds) > 1
    threads = threads_per_worker(min(backend.workers, len(seeds))) if side_by_side else 0
    task = RecipeSeed(str(out), data, teacher, dagger_cfg, delay, threads, progress and not side_by_side)
    results = dict(run_tasks(task, list(seeds), backend if side_by_side else Backend(), ordered=True))
    daggers = {seeds[k]: r["dagger"] for k, r in results.items()}
    delays = {seeds[k]: r["delay"] for k, r in results.items() if r["delay"] is not None}
    return daggers, delays


def dagger_start(folder: Path) -> Path:
    """The student a seed's DAgger rounds start from: its ``best.pt``'s EMA weights alone, in the form
    ``birodiff ship`` writes a ``policy.pt`` (``make dagger`` starts from the shipped one; fine-tuning
    ``best.pt`` itself would start from its raw weights). Written once, atomically, as
    ``folder/student.pt``; evaluated, ``best.pt`` runs the same weights."""
    start = folder / "student.pt"
    if not start.exists():
        kind, model, normalizer, info, _ = checkpoint.load(folder / "best.pt", use_ema=True)
        checkpoint.save(start, kind, model.config, model, normalizer, portable_record(info))
    return start


# The recipe's checkpoints: trained on the demos, after DAgger, after the delay stage.
STAGES = ("student", "dagger", "delay")


def stage_checkpoint(out: Path, seed: int, stage: str, dagger: DaggerConfig | None = None) -> Path:
    """Where a stage of one seed lies in a study folder (the DAgger stage's under the run's ``dagger``
    settings: its last round's student, or its consolidation's)."""
    folder = out / f"seed_{seed}"
    if stage == "student":
        return folder / "best.pt"
    if stage == "delay":
        return consolidated(folder / "delay")
    if dagger is None:
        raise ValueError("stage_checkpoint: the DAgger stage needs the run's settings")
    return dagger.final_student(folder / "dagger")
