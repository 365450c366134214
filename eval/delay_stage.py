"""The delay stage: the recipe that gave ``diffusion_dagger_delay`` (shipped 2026-12-20 to 2026-12-24)
after the DAgger rounds of ``first_rounds``.

1. A second ``birodiff dagger`` run from the first run's last student and aggregate: short episodes
   (3 s) from rest at both speeds, the student alone acting (beta 0), so that its rounds hold some
   400 and 800 starts where a recipe round of 10 s episodes holds about 120. One round under 2 control
   steps of action delay, where the five-round student still fell at the start of every cell, then
   one push round under every perturbation at once with pushes every 1.5 s.
2. Consolidation: the last round's student trained for 60 more epochs on that round's aggregate,
   with noisy observations and clean labels (``birodiff train --init``). A DAgger round's 30 epochs
   end with the learning rate decayed to zero while the validation loss still falls.

``birodiff seed-study --dagger --delay-stage`` runs it per seed after ``first_rounds``. Measured in
docs/2026-12-20-dagger-delay-shipped.md; the shipped recipe since is ``birodiff dagger``'s defaults
(docs/2026-12-24-wide-recipe-shipped.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from biro_model.atomic import write_json
from biro_model.log import log_line
from diffusion.config import TrainConfig
from eval.dagger import DaggerConfig, PushRounds, dagger, fine_tune

# Every perturbation of the robustness table at once, pushed every 1.5 s in place of 5, with 1-2
# steps of delay in place of 0-2.
EVERY_PERTURBATION_FAST = "obs_noise=1,push=0.5,push_every=1.5,delay=1:2,mass=-0.123:0.123,friction=0.4:1.5"


def first_rounds() -> DaggerConfig:
    """The DAgger run the stage starts from: three rounds under every perturbation and two push
    rounds, each fine-tuned with noisy observations (the env's scale), no consolidation (the
    recipe of ``birodiff dagger`` before 2026-12-24)."""
    noisy = replace(DaggerConfig().train, obs_noise=1.0)
    return DaggerConfig(train=noisy, consolidate=None, push=PushRounds())  # the run's teacher labels its push rounds


def _delayed_starts() -> DaggerConfig:
    # Each round's fine-tune is first_rounds' (30 epochs, lr 3e-4, observation noise 1).
    return replace(
        first_rounds(),
        rounds=1,
        beta0=0.0,
        perturb="delay=2",
        episode_s=3.0,
        push=PushRounds(rounds=1, perturb=EVERY_PERTURBATION_FAST, speeds=(0.3, 1.0)),
    )


@dataclass(frozen=True)
class DelayStage:
    dagger: DaggerConfig = field(default_factory=_delayed_starts)
    consolidate: TrainConfig = field(default_factory=lambda: TrainConfig(epochs=60, lr=3e-4, obs_noise=1.0))


def first_run_outputs(first: str | Path, rounds: int) -> tuple[Path, Path]:
    """A DAgger run's last student and aggregate after ``rounds`` rounds."""
    folder = Path(first) / "rounds" / str(rounds)
    return folder / "train" / "latest.pt", folder / "aggregate.h5"


def consolidated(out: str | Path) -> Path:
    """The stage's final checkpoint in its folder."""
    return Path(out) / "consolidate" / "latest.pt"


def run_delay_stage(
    first: str | Path,
    rounds: int,
    teacher: str,
    out: str | Path,
    stage: DelayStage | None = None,
    seed: int = 0,
    progress: bool = True,
    log=log_line,
) -> dict:
    """Run (or continue) the stage from the DAgger run ``first`` after its ``rounds`` rounds, into
    ``out``/dagger/ and ``out``/consolidate/; -> a summary with the final checkpoint. A killed run
    continues: the DAgger rounds as ``birodiff dagger`` does, the consolidation from its
    ``latest.pt``; a finished consolidation (``done.json``) is kept."""
    stage = stage or DelayStage()
    out = Path(out)
    student, aggregate = first_run_outputs(first, rounds)
    config = replace(stage.dagger, seed=seed)
    rounds_summary = dagger(str(student), teacher, [str(aggregate)], out / "dagger", config, progress, log)
    delayed, delayed_aggregate = first_run_outputs(out / "dagger", config.total_rounds)
    folder = out / "consolidate"
    done = folder / "done.json"
    if not done.exists():
        summary = fine_tune(
            delayed_aggregate,
            folder,
            replace(stage.consolidate, seed=seed),
            str(delayed),
            "diffusion",
            progress,
            teacher,
        )
        write_json(done, {"train": summary, "config": asdict(stage.consolidate), "seed": seed})
    return {"out_dir": str(out), "student": str(consolidated(out)), "rounds": rounds_summary["rounds"]}
