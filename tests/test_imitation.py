"""fit-report: a policy's open-loop action error on a dataset's labels, split by episode phase."""

from __future__ import annotations

import json

import numpy as np
import pytest

from biro_model.data.io import DatasetReader
from biro_model.data.synthetic import synthetic_dataset
from biro_model.robot_config import RobotConfig
from eval.cli import main
from eval.imitation import ImitationConfig, imitation_report


def test_the_stand_controllers_error_is_the_labels_distance_from_the_default_pose(tmp_path):
    data = synthetic_dataset(tmp_path / "d.h5", 1200, "rl", 0, episode_steps=300)  # 4 episodes of 6 s
    report = imitation_report("stand", data, ImitationConfig(episodes_per_cell=0, start_s=1.0, worst=3))
    with DatasetReader(data) as reader:
        labels, time = reader.read("actions").astype(np.float64), reader.read("time")
    error = np.asarray(RobotConfig().default_joint_pos) - labels
    start = time <= 1.0
    overall = report["overall"]
    assert overall["steps"] == 1200 and overall["start"]["steps"] == start.sum() == 4 * 51
    assert overall["start"]["mse"] == pytest.approx(np.mean(error[start] ** 2), rel=1e-6)
    assert overall["walk"]["mse"] == pytest.approx(np.mean(error[~start] ** 2), rel=1e-6)
    assert overall["rmse_per_joint"] == pytest.approx(np.sqrt(np.mean(error**2, axis=0)), abs=1e-5)
    (cell,) = report["cells"]
    assert (cell["source"], cell["terrain"], cell["speed"], cell["episodes"]) == ("rl", "flat", 1.0, 4)
    assert cell["start_share"] == pytest.approx(np.sum(error[start] ** 2) / np.sum(error**2), rel=1e-6)
    # The worst steps, largest first, each naming the step it came from.
    gaps = [abs(w["label"] - w["action"]) for w in report["worst"]]
    assert gaps == sorted(gaps, reverse=True) and gaps[0] == pytest.approx(np.abs(error).max(), rel=1e-5)


def test_episodes_per_cell_draws_a_seeded_subset(tmp_path):
    data = synthetic_dataset(tmp_path / "d.h5", 1200, "rl", 0, episode_steps=100)  # 12 episodes
    a = imitation_report("stand", data, ImitationConfig(episodes_per_cell=5, seed=1))
    b = imitation_report("stand", data, ImitationConfig(episodes_per_cell=5, seed=1))
    c = imitation_report("stand", data, ImitationConfig(episodes_per_cell=5, seed=2))
    assert a["overall"]["steps"] == 500 and a["overall"] == b["overall"] and a["overall"] != c["overall"]


def test_fit_report_cli_writes_its_report_and_refuses_the_mpc_teacher(tmp_path, capsys):
    data = synthetic_dataset(tmp_path / "d.h5", 600, "rl", 0, episode_steps=300)
    out = tmp_path / "fit"
    assert main(["fit-report", "--controller", "stand", "--data", str(data), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads((out / "fit.json").read_text())["overall"] == printed["overall"]
    assert "| rl | flat | 1 | start |" in (out / "fit.md").read_text()
    # The MPC teacher's action depends on its own gait state: refused in one line, before any work.
    assert main(["fit-report", "--controller", "mpc", "--data", str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "observation alone" in err[0]
    assert main(["fit-report", "--controller", "stand", "--data", str(data), "--start-s", "-1"]) == 2
    assert "start_s" in capsys.readouterr().err
