import json
from pathlib import Path

import numpy as np
import pytest

from biro_model.errors import ConfigError
from eval.cli import main
from eval.controllers import StandController
from eval.evaluate import EvalConfig, cell_metrics, parse_sweep, run_cell


def test_cell_metrics_on_hand_made_episodes():
    episodes = [
        {"survival_s": 60.0, "survived": True, "speed_mean": 1.0, "speed_error_mean": 0.05, "fall_cause": "none"},
        {"survival_s": 20.0, "survived": False, "speed_mean": 0.8, "speed_error_mean": 0.25, "fall_cause": "tilt"},
    ]
    m = cell_metrics(episodes)
    assert m["episodes"] == 2 and m["success_rate"] == 0.5
    assert m["survival_mean_s"] == 40.0 and m["survival_min_s"] == 20.0
    assert m["speed_mean"] == pytest.approx(0.9) and m["speed_error_mean"] == pytest.approx(0.15)
    assert m["fall_causes"] == ["tilt"]


def test_holding_the_default_pose_falls_and_is_reported_with_its_cause():
    episodes = run_cell(StandController(), "flat", 0.3, EvalConfig(episodes=3, duration=5.0))
    assert all(not e["survived"] and e["survival_s"] < 2.0 for e in episodes)
    assert {e["fall_cause"] for e in episodes} <= {"base_low", "tilt", "body_contact"}


def test_sweep_spec_parsing():
    kind, key, values = parse_sweep("slope:deg=0..25:5")
    assert (kind, key) == ("slope", "deg") and values.tolist() == [0, 5, 10, 15, 20, 25]
    with pytest.raises(ConfigError, match="sweep"):
        parse_sweep("slope:deg=steep")


def test_results_json_schema_and_table(tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(
        [
            "eval",
            "--controller",
            "stand",
            "--terrains",
            "flat,rough",
            "--speeds",
            "0.3",
            "--episodes",
            "2",
            "--duration",
            "2",
            "--sweep",
            "slope:deg=0..4:2",
            "--video",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    keys = {
        "controller",
        "terrain",
        "speed",
        "episodes",
        "success_rate",
        "survival_mean_s",
        "survival_min_s",
        "speed_mean",
        "speed_error_mean",
    }
    assert len(results["cells"]) == 2 and all(keys <= set(c) for c in results["cells"])
    assert len(results["episodes"]) == 4 and {"survival_s", "distance_m", "fall_cause"} <= set(results["episodes"][0])
    assert results["sweeps"][0]["hardest_survived"] is None  # falls even on flat ground
    table = (out / "table.md").read_text()
    assert "paper (diffusion)" in table and "up to 16.7 deg" in table and "| stand | 0.3 m/s |" in table
    assert (out / "results.png").exists() and len(list((out / "videos").glob("*.mp4"))) == 2


def test_unknown_controller_is_a_clear_error(tmp_path, capsys):
    assert main(["eval", "--controller", "pid", "--out", str(tmp_path)]) == 2
    assert "controller 'pid'" in capsys.readouterr().err


def test_pipeline_smoke(tmp_path):
    from eval.pipeline import run_pipeline

    results = run_pipeline("smoke", tmp_path / "smoke", progress=False)
    assert results["pipeline"]["merged_steps"] == 2 * 6 * 150  # both teachers filled every cell
    assert results["pipeline"]["short_cells"] == []
    # The MPC teacher starts from rest on the RL teacher's first foot: one start mode in the data.
    from biro_model.data.io import DatasetReader
    from biro_model.data.merge import summarise

    with DatasetReader(tmp_path / "smoke" / "data" / "merged.h5") as reader:
        merged = summarise(reader)
    foot = results["pipeline"]["first_swing"]
    for source in ("rl", "mpc"):
        starts = merged["per_source"][source]["first_swing"]
        assert starts[foot] > 0 and starts[{"left": "right", "right": "left"}[foot]] == 0, (source, starts)
    assert merged.get("start_mode_warning") is None
    assert {c["controller"].split(":")[0] for c in results["cells"]} == {"diffusion", "rl"}
    assert (tmp_path / "smoke" / "table.md").exists() and (tmp_path / "smoke" / "diffusion" / "best.pt").exists()
    assert np.isfinite(results["pipeline"]["total_s"])
    startup = results["pipeline"]["startup_check"]  # a 2-epoch policy: reported, and it falls
    assert not startup["passed"] and [r["speed"] for r in startup["speeds"]] == [0.3, 1.0]


def test_report_combines_results_of_one_protocol_and_refuses_mixed_ones(tmp_path, capsys):
    def run(name, terrains, duration):
        args = ["eval", "--controller", "stand", "--terrains", terrains, "--speeds", "0.3", "--episodes", "1"]
        assert main([*args, "--duration", duration, "--out", str(tmp_path / name), "--json"]) == 0
        return str(tmp_path / name / "results.json")

    a, b, c = run("a", "flat", "1"), run("b", "rough", "1"), run("c", "flat", "2")
    assert main(["report", a, b, "--out", str(tmp_path / "ab"), "--json"]) == 0
    combined = json.loads((tmp_path / "ab" / "results.json").read_text())
    assert [cell["terrain"] for cell in combined["cells"]] == ["flat", "rough"]
    assert len(combined["episodes"]) == 2 and (tmp_path / "ab" / "table.md").exists()
    again = run("a2", "flat", "1")  # the flat cell re-measured: its row and episodes replace the first
    assert main(["report", a, b, again, "--out", str(tmp_path / "aba"), "--json"]) == 0
    combined = json.loads((tmp_path / "aba" / "results.json").read_text())
    assert len(combined["cells"]) == 2 and len(combined["episodes"]) == 2
    # A combined file combines again, keeping its sources' commands.
    assert main(["report", str(tmp_path / "ab" / "results.json"), again, "--out", str(tmp_path / "r2")]) == 0
    assert len(json.loads((tmp_path / "r2" / "results.json").read_text())["commands"]) == 3
    capsys.readouterr()
    assert main(["report", a, c, "--out", str(tmp_path / "ac")]) == 2
    assert "'duration' is 2.0" in capsys.readouterr().err


def test_report_pools_draws_of_other_episode_seeds_into_the_one_larger_evaluation(tmp_path, capsys):
    """Draws of episode seeds 0-1 and 2-3 pooled are the 4-episode evaluation of seeds 0-3, cell
    by cell, with each draw's walked count; a draw given twice or another protocol is refused."""

    def run(name, seed, episodes, duration="2"):
        args = ["eval", "--controller", "rl", "--controller", "stand", "--terrains", "rough", "--speeds", "1"]
        args += [
            "--episodes",
            str(episodes),
            "--duration",
            duration,
            "--seed",
            str(seed),
            "--sweep",
            "slope:deg=0..4:4",
        ]
        assert main([*args, "--out", str(tmp_path / name), "--json"]) == 0
        return str(tmp_path / name / "results.json")

    first, second, whole = run("s0", 0, 2), run("s2", 2, 2), run("all", 0, 4)
    assert main(["report", "--pool", first, second, "--out", str(tmp_path / "pooled"), "--json"]) == 0
    pooled = json.loads((tmp_path / "pooled" / "results.json").read_text())
    expected = json.loads(Path(whole).read_text())
    for cell, reference in zip(pooled["cells"], expected["cells"], strict=True):
        assert {k: cell[k] for k in reference} == reference
    walked = {c["controller"]: (c["walked"], c["walked_per_draw"]) for c in pooled["cells"]}
    assert walked == {"rl": (4, [2, 2]), "stand": (0, [0, 0])}
    assert [e["seed"] for e in pooled["episodes"] if e["controller"] == "rl"] == [0, 1, 2, 3]
    assert pooled["config"]["episodes"] == 4 and pooled["config"]["seed"] == [0, 2]
    assert [s["hardest_per_draw"] for s in pooled["sweeps"]] == [[4.0, 4.0], [None, None]]
    table = (tmp_path / "pooled" / "table.md").read_text()
    assert "pooled from 2 draws (seeds 0, 2)" in table and "| 4 of 4 (2, 2) |" in table
    capsys.readouterr()
    assert main(["report", "--pool", first, first, "--out", str(tmp_path / "twice")]) == 2
    assert "episode seed 0 is already in" in capsys.readouterr().err
    assert main(["report", "--pool", first, run("d3", 2, 2, duration="3"), "--out", str(tmp_path / "mixed")]) == 2
    assert "'duration' is 3.0" in capsys.readouterr().err
    assert not (tmp_path / "twice").exists() and not (tmp_path / "mixed").exists()


def test_cells_in_parallel_processes_give_the_serial_results():
    """To the last bit, with the diffusion policy's matrix products too: the driver's two BLAS
    threads summed them in another order than a worker's one, and its episodes drifted from the
    first step (so a cell's result depended on the other controllers of the run)."""
    from eval.controllers import parse_controller
    from eval.evaluate import EvalConfig, evaluate

    controllers = dict([parse_controller("stand"), parse_controller("rl"), parse_controller("diffusion")])
    config = EvalConfig(terrains=("flat", "rough"), speeds=(1.0,), episodes=2, duration=1.5)
    serial = evaluate(controllers, config, progress=False, workers=1)
    parallel = evaluate(controllers, config, progress=False, workers=2)
    assert parallel["cells"] == serial["cells"] and parallel["episodes"] == serial["episodes"]
    assert [c["controller"] for c in parallel["cells"]] == ["stand", "stand", "rl", "rl", "diffusion", "diffusion"]


def test_robustness_compares_each_controller_with_the_first_cell_by_cell(tmp_path):
    from eval.cli import main
    from eval.robustness import PERTURBATIONS, summarise

    args = ["robustness", "--controller", "rl", "--controller", "stand", "--terrains", "flat", "--speeds", "0.3"]
    args += ["--episodes", "2", "--duration", "1.5", "--perturbations", "none,obs_noise,all", "--out", str(tmp_path)]
    assert main(args) == 0
    result = json.loads((tmp_path / "results.json").read_text())
    rows = {(r["perturbation"], r["controller"]): r for r in result["rows"]}
    assert rows[("none", "rl")]["survived"] == 2 and rows[("none", "stand")]["survived"] == 0  # stand falls
    assert rows[("all", "rl")]["spec"] == PERTURBATIONS["all"]
    summary = {(s["perturbation"], s["controller"]): s for s in result["summary"]}
    assert summary[("none", "stand")]["cells_below_baseline"] == ["flat@0.3"]
    assert summary[("none", "rl")]["cells_below_baseline"] == []
    assert "below in flat@0.3" in (tmp_path / "table.md").read_text()
    fake = [dict(rows[("none", "rl")], controller="x", survived=3)]
    assert summarise([*fake, rows["none", "rl"]], "rl")[0]["cells_below_baseline"] == []
    # Episode by episode: stand fell in both episodes the teacher walked (McNemar: p = 2 / 2^2).
    assert summary[("none", "stand")]["paired"] == {
        "pairs": 2,
        "baseline_only": 2,
        "controller_only": 0,
        "p_value": 0.5,
    }
    assert "paired" not in summary[("none", "rl")]
    assert "fell alone 2, walked alone 0, p 0.5" in (tmp_path / "table.md").read_text()
    assert {e["seed"] for e in result["episodes"] if e["controller"] == "stand"} == {0, 1}
    # Each episode records the robot it drew: the same seed, the same robot for every controller.
    robots = {(e["perturbation"], e["controller"], e["seed"]): e["robot"] for e in result["episodes"]}
    assert robots[("none", "rl", 0)] == {"friction": 1.0, "mass_offset_kg": 0.0, "delay_steps": 0}
    drawn = robots[("all", "rl", 1)]
    assert 0.4 <= drawn["friction"] <= 1.5 and abs(drawn["mass_offset_kg"]) <= 0.123
    assert drawn["delay_steps"] in (0, 1, 2) and drawn == robots[("all", "stand", 1)]
    assert robots[("all", "rl", 0)] != drawn
    # stand falls within 1.5 s, before the first push (every 5 s): no push before its falls.
    assert all(e["push_before_fall"] is None for e in result["episodes"])
    no_kick = {"falls": 2, "forward": 0, "backward": 0, "lateral": 0}
    assert summary[("all", "stand")]["falls_after_push"] == no_kick
    assert "falls_after_push" not in summary[("obs_noise", "stand")]


def test_robustness_draws_pool_with_report_paired_over_every_draw(tmp_path, capsys):
    """Two robustness draws (episode seeds 0.. and 10..) pooled by `report --pool`: each cell holds both
    draws' episodes and the pairing runs over all of them; the same draw twice, robustness results
    without --pool or mixed with eval results are one-line mistakes."""
    from eval.cli import main

    args = ["robustness", "--controller", "rl", "--controller", "stand", "--terrains", "flat", "--speeds", "0.3"]
    args += ["--episodes", "2", "--duration", "1.5", "--perturbations", "none"]
    for seed in (0, 10):
        assert main([*args, "--seed", str(seed), "--out", str(tmp_path / f"s{seed}")]) == 0
    draws = [str(tmp_path / f"s{seed}" / "results.json") for seed in (0, 10)]
    assert main(["report", "--pool", *draws, "--out", str(tmp_path / "pooled")]) == 0
    pooled = json.loads((tmp_path / "pooled" / "results.json").read_text())
    rows = {r["controller"]: r for r in pooled["rows"]}
    assert (rows["rl"]["survived"], rows["rl"]["episodes"], rows["stand"]["survived"]) == (4, 4, 0)
    stand = next(s for s in pooled["summary"] if s["controller"] == "stand")
    assert stand["paired"] == {"pairs": 4, "baseline_only": 4, "controller_only": 0, "p_value": 2 / 16}
    assert pooled["config"]["seed"] == [0, 10] and "seeds 0.., 10.." in (tmp_path / "pooled" / "table.md").read_text()
    capsys.readouterr()
    for extra, text in (
        (["--pool", draws[0], draws[0]], "met twice"),
        ([*draws], "give --pool"),
    ):
        assert main(["report", *extra, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert text in err and err.count("\n") == 1, err
    assert not (tmp_path / "bad").exists()


def test_mcnemar_exact_is_the_two_sided_binomial_tail_of_the_discordant_pairs():
    from eval.robustness import mcnemar_exact

    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(5, 0) == mcnemar_exact(0, 5) == 2 / 32
    assert abs(mcnemar_exact(9, 1) - 2 * 11 / 1024) < 1e-15  # P(X <= 1), X ~ B(10, 1/2), both tails


def test_falls_after_a_push_are_counted_by_the_kicks_direction():
    from eval.robustness import falls_after_push, kick_direction

    assert [kick_direction(k) for k in ([0.4, 0.1], [-0.3, 0.2], [0.1, -0.4])] == ["forward", "backward", "lateral"]

    def episode(survived, push):
        return {"perturbation": "all", "controller": "c", "survived": survived, "push_before_fall": push}

    episodes = [
        episode(True, None),
        episode(False, None),  # fell before any push
        episode(False, {"kick_mps": [-0.4, 0.1], "s_before_fall": 0.7}),
        episode(False, {"kick_mps": [0.1, 0.45], "s_before_fall": 0.5}),
        episode(False, {"kick_mps": [0.1, -0.45], "s_before_fall": 3.0}),  # long after its push
        {**episode(False, {"kick_mps": [-0.4, 0.0], "s_before_fall": 0.2}), "controller": "other"},
    ]
    assert falls_after_push(episodes, "all", "c") == {"falls": 4, "forward": 0, "backward": 1, "lateral": 1}


class _ToyController:
    """A new policy kind: the default pose plus a small sway (it falls like stand)."""

    name = "toy"

    def reset(self, ids):
        pass

    def act(self, observations, info=None):
        return StandController().act(observations) + 0.01


def test_a_registered_controller_kind_runs_through_the_cli(tmp_path, capsys):
    from eval.controllers import REGISTRY, ControllerKind, register

    register("toy", ControllerKind(lambda path, options, seed: _ToyController(), help="a test's toy"))
    try:
        argv = ["eval", "--controller", "toy", "--terrains", "flat", "--speeds", "0.3", "--episodes", "2"]
        assert main([*argv, "--duration", "1", "--workers", "1", "--out", str(tmp_path), "--json"]) == 0
        cells = json.loads(capsys.readouterr().out)["cells"]
        assert [c["controller"] for c in cells] == ["toy"] and cells[0]["episodes"] == 2
    finally:
        REGISTRY.pop("toy")


@pytest.mark.parametrize("name", ["diffusion_dagger_push", "diffusion_dagger_delay"])
def test_a_retired_name_says_what_replaced_it(name):
    """Names once shipped are refused in one line that points to diffusion_dagger and the page."""
    from eval.controllers import REGISTRY, resolve

    assert name not in REGISTRY
    with pytest.raises(ConfigError, match=r"no longer shipped: diffusion_dagger .*wide-recipe-shipped\.md"):
        resolve(f"{name}?sampler=ddim")


def test_every_shipped_name_resolves_to_its_checkpoint_of_the_expected_kind():
    """Each registered name with a shipped checkpoint finds it and reads the kind it expects."""
    from eval.controllers import REGISTRY, resolve

    shipped = [name for name, kind in REGISTRY.items() if kind.checkpoint_kind is not None]
    assert {
        "diffusion",
        "diffusion_rl",
        "diffusion_mpc",
        "diffusion_dagger",
        "bc",
        "rl",
    } <= set(shipped)
    for name in shipped:
        _, kind, path, _ = resolve(name)
        assert path is not None and path.endswith(f"{kind.default or name}/policy.pt"), (name, path)


def test_artefacts_record_paths_that_travel(tmp_path, monkeypatch):
    """A shipped checkpoint is recorded as checkpoints/<name>/policy.pt wherever it is installed; a
    path under the working directory relative to it; anything else by its file name."""
    from biro_model.shipped import portable_path, shipped_checkpoint

    assert portable_path(shipped_checkpoint("rl")) == "checkpoints/rl/policy.pt"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    assert portable_path(tmp_path / "runs" / "x.pt") == "runs/x.pt"
    assert portable_path("/elsewhere/y.pt") == "y.pt"
    from biro_model.shipped import portable_record

    assert portable_path("/opt/env/biro_model/shipped_checkpoints/rl/policy.pt") == "checkpoints/rl/policy.pt"
    record = {"a": [str(shipped_checkpoint("rl")), "rl"], "b": {"path": "/elsewhere/y.pt", "n": 3}}
    assert portable_record(record) == {"a": ["checkpoints/rl/policy.pt", "rl"], "b": {"path": "y.pt", "n": 3}}
