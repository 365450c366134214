import json

import biro_model.model_check as model_check
from biro_model.scene import build_scene
from eval.cli import main


def test_pinocchio_and_mujoco_agree():
    rows = model_check.run_model_check(configurations=20)
    assert all(r.ok for r in rows), model_check.format_rows(rows)
    assert any("foot positions (20 configs" in r.name for r in rows)


def test_a_mass_mismatch_is_reported(monkeypatch, capsys):
    def heavier_shank(robot, terrain):
        scene = build_scene(robot, terrain)
        scene.model.body_mass[scene.model.body("FL_LOWER_LEG").id] += 1e-3
        return scene

    monkeypatch.setattr(model_check, "build_scene", heavier_shank)
    rows = {r.name.split(" (")[0]: r for r in model_check.run_model_check(configurations=3)}
    assert not rows["total mass"].ok and not rows["per-link mass"].ok
    assert not rows["robot centre of mass"].ok
    assert rows["foot positions"].ok  # kinematics unaffected
    assert main(["model-check", "--json", "--configs", "3"]) == 1
    assert json.loads(capsys.readouterr().out)["ok"] is False


def test_cli_json(capsys):
    assert main(["model-check", "--json", "--configs", "20"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and len(report["checks"]) >= 10
