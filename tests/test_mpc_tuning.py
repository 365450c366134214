import json

import numpy as np
import pytest

from biro_model.errors import ConfigError
from eval.cli import main
from eval.controllers import parse_controller
from mpc_teacher.config import MPCConfig, load_config
from mpc_teacher.tuning import SPACE, cell_score, decode, encode


def test_shipped_gains_lie_inside_the_search_space_and_round_trip():
    config = MPCConfig()
    u = encode(config)
    assert np.all((u > 0.0 - 1e-12) & (u < 1.0 + 1e-12))
    back = decode(u, MPCConfig(swing_height=0.05))
    for name in SPACE:
        assert getattr(back, name) == pytest.approx(getattr(config, name), rel=1e-9)
    assert back.ik_iterations == config.ik_iterations  # fields outside the space come from the base


def test_decode_repairs_the_minimum_step_time():
    u = np.full(len(SPACE), 0.5)
    names = list(SPACE)
    u[names.index("step_time")], u[names.index("step_time_min")] = 0.0, 1.0  # min 0.30 > nominal 0.14
    config = decode(u, MPCConfig())  # MPCConfig would reject min > nominal
    assert config.step_time_min == config.step_time == pytest.approx(SPACE["step_time"][0])


def test_cell_score_by_hand():
    # survival shares 1 and 0.5; speed errors 0.05 and 0.5 -> tracking 0.85 and 0
    assert cell_score(np.array([20.0, 10.0]), np.array([1.05, 0.5]), 20.0, 1.0) == pytest.approx(0.85 / 2)


def test_load_config_reads_a_tune_record_and_names_bad_fields(tmp_path):
    good = tmp_path / "best.json"
    good.write_text(json.dumps({"score": 1.0, "config": {"step_time": 0.2, "ik_iterations": 4}}))
    config = load_config(good)
    assert config.step_time == 0.2 and config.ik_iterations == 4 and config.base_height == MPCConfig().base_height
    typo = tmp_path / "typo.json"
    typo.write_text(json.dumps({"step_tme": 0.2}))
    with pytest.raises(ConfigError, match=r"typo.json.*step_tme"):
        load_config(typo)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"ik_iterations": 2.5}))
    with pytest.raises(ConfigError, match=r"ik_iterations.*expected int"):
        load_config(wrong)
    with pytest.raises(ConfigError, match="no such MPC config"):
        load_config(tmp_path / "missing.json")
    foot = tmp_path / "foot.json"
    foot.write_text(json.dumps({"first_swing": "right"}))
    assert load_config(foot).first_swing == "right"
    foot.write_text(json.dumps({"first_swing": 1}))
    with pytest.raises(ConfigError, match=r"first_swing.*expected str"):
        load_config(foot)


def test_mpc_tune_end_to_end_writes_trials_and_a_loadable_best(tmp_path, capsys):
    out = tmp_path / "tune"
    args = ["mpc-tune", "--cell", "flat@0.3", "--trials", "3", "--population", "3", "--episodes", "1"]
    args += ["--duration", "1", "--workers", "1", "--out", str(out), "--json"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert len(trials) == summary["trials"] == 3
    assert trials[0]["config"] == vars(MPCConfig())  # generation 0 starts at the shipped gains
    assert summary["best_score"] == max(t["score"] for t in trials)
    assert 0.0 < summary["best_score"] <= 1.0
    # the best config drives the controller and the demos
    _label, make = parse_controller(f"mpc:{out / 'best.json'}")
    assert make().config == load_config(out / "best.json")
    assert main(args) == 2  # a second search does not append to the old trials (ConfigError)
    assert "exists" in capsys.readouterr().err
