"""The start-up check: does a controller get going from rest without falling?

Measured failure mode of learned policies (docs/results, session notes): two diffusion policies
trained by the same recipe on datasets of the same kind can differ in how they leave the standing
pose; a fragile one leans back and falls in the first second on flat ground, before any terrain
matters. A table run exposes that only after minutes; this check takes seconds, so ``birodiff ship``
runs it on every learned policy before it writes anything, and the pipeline reports it.

Protocol: ``robots`` robots (episode seeds ``seed .. seed + robots - 1``, apart from the evaluation's
0..9), each on ``terrain`` for ``seconds`` at each speed of ``speeds``, started and commanded exactly
as an evaluation episode (the operator's ramp from rest). A robot that falls is a failure; the check
passes when at most ``max_falls`` robots fall in every speed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

from biro_model.controller import Controller
from biro_model.errors import ConfigError
from eval.evaluate import EvalConfig, cell_metrics, run_cell


@dataclass(frozen=True)
class StartupCheckConfig:
    robots: int = 10
    seconds: float = 3.0  # the measured falls happen within ~1 s; 3 s covers the ramp to 1 m/s
    speeds: tuple[float, ...] = (0.3, 1.0)
    terrain: str = "flat"
    seed: int = 1000  # episode seeds seed .. seed + robots - 1
    max_falls: int = 0  # per speed

    def __post_init__(self) -> None:
        if self.robots < 1 or self.seconds <= 0 or not self.speeds or self.max_falls < 0:
            raise ConfigError(
                f"start-up check: expected robots >= 1, seconds > 0, speeds, max_falls >= 0; found {self}"
            )


def startup_check(make: Callable[[], Controller], config: StartupCheckConfig | None = None) -> dict:
    """-> {"passed", "config", "speeds": [{speed, falls, robots, survival_min_s, fall_causes}]}."""
    config = config or StartupCheckConfig()
    eval_config = replace(EvalConfig(), episodes=config.robots, duration=config.seconds, seed=config.seed)
    rows = []
    for speed in config.speeds:
        episodes = run_cell(make(), config.terrain, speed, eval_config)
        cell = cell_metrics(episodes)
        falls = sum(not e["survived"] for e in episodes)
        rows.append(
            {
                "speed": speed,
                "robots": config.robots,
                "falls": falls,
                "survival_min_s": cell["survival_min_s"],
                "fall_causes": cell["fall_causes"],
            }
        )
    passed = all(r["falls"] <= config.max_falls for r in rows)
    return {"passed": passed, "config": asdict(config), "speeds": rows}


def describe(result: dict) -> str:
    """One line per speed, e.g. ``1 m/s: 4/10 fell (first at 0.84 s: tilt)``."""
    parts = []
    for r in result["speeds"]:
        if r["falls"]:
            causes = ", ".join(r["fall_causes"])
            parts.append(
                f"{r['speed']:g} m/s: {r['falls']}/{r['robots']} fell (first at {r['survival_min_s']:.2f} s: {causes})"
            )
        else:
            parts.append(f"{r['speed']:g} m/s: 0/{r['robots']} fell")
    c = result["config"]
    return f"start-up check ({c['terrain']}, {c['seconds']:g} s, seeds {c['seed']}..): " + "; ".join(parts)
