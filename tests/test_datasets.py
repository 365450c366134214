import hashlib
import json
import shutil
from dataclasses import replace

import h5py
import numpy as np
import pytest

from biro_model.contract import HISTORY, STATE_DIM, ControlRate, histories_from_episode
from biro_model.data.io import DatasetReader, DatasetWriter, partial_paths
from biro_model.data.loader import DemoLoader
from biro_model.data.merge import merge_datasets
from biro_model.data.schema import build_metadata
from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from biro_model.robot_config import RobotConfig
from eval.cli import main


@pytest.fixture
def pair(tmp_path):
    a = synthetic_dataset(tmp_path / "rl.h5", 3000, "rl", 0, episode_steps=300)
    b = synthetic_dataset(tmp_path / "mpc.h5", 2000, "mpc", 1, episode_steps=250)
    return a, b


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_cli(capsys, *argv):
    code = main(list(map(str, argv)))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_merge_keeps_episodes_and_labels_sources(pair, tmp_path, capsys):
    out = tmp_path / "merged.h5"
    code, stdout, _ = run_cli(capsys, "merge", *pair, "-o", out, "--json")
    assert code == 0
    report = json.loads(stdout)
    assert report["episodes"] == 10 + 8 and report["steps"] == 5000
    assert report["sources"] == {"mpc": 2000, "rl": 3000}
    with DatasetReader(out) as merged:
        episodes = merged.episodes()
        assert [e.length for e in episodes] == [300] * 10 + [250] * 8
        assert {e.source for e in episodes} == {"rl", "mpc"}
        with DatasetReader(pair[0]) as rl:
            np.testing.assert_array_equal(merged.read("states", 0, 3000), rl.read("states"))
        assert merged.metadata["source"]["kind"] == "merged"


def test_balance_cell_equalises_steps(pair, tmp_path):
    report = merge_datasets(list(pair), tmp_path / "balanced.h5", balance="cell")
    assert report.summary["sources"] == {"mpc": 2000, "rl": 2000}
    assert all(c["steps"] == 2000 for c in report.summary["cells"])


def test_data_info_json_keys(pair, capsys):
    code, stdout, _ = run_cli(capsys, "data-info", pair[0], "--json")
    info = json.loads(stdout)
    assert code == 0 and info["episodes"] == 10 and info["steps"] == 3000 and info["control_hz"] == 50.0
    assert info["sources"] == {"rl": 3000}
    assert info["cells"][0]["source"] == "rl" and info["cells"][0]["steps"] == 3000


def _corrupt(path):
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(data[: len(data) // 2]))


def _strip_metadata(path):
    with h5py.File(path, "a") as f:
        del f.attrs["metadata"]


def _wrong_shape(path):
    with h5py.File(path, "a") as f:
        del f["steps/actions"]
        f["steps"].create_dataset("actions", data=np.zeros((3000, 5), dtype=np.float32))


BAD_INPUTS = {
    "truncated": (_corrupt, "truncated or corrupt"),
    "missing_metadata": (_strip_metadata, "metadata"),
    "wrong_shape": (_wrong_shape, "steps/actions expected shape (3000, 6), found (3000, 5)"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_file_is_refused_cleanly(case, pair, tmp_path, capsys):
    bad = tmp_path / f"{case}.h5"
    shutil.copy(pair[0], bad)
    BAD_INPUTS[case][0](bad)
    before = {p: digest(p) for p in (bad, pair[1])}
    out = tmp_path / "out.h5"
    code, _, err = run_cli(capsys, "merge", bad, pair[1], "-o", out)
    assert code != 0 and BAD_INPUTS[case][1] in err and str(bad) in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists() and not partial_paths(out)
    assert before == {p: digest(p) for p in before}


def test_a_folder_or_a_text_file_given_as_a_dataset_is_one_line(tmp_path, capsys):
    (tmp_path / "notes.h5").write_text("not a dataset\n")
    cases = ((tmp_path, "a folder, expected a dataset file (.h5)"), (tmp_path / "notes.h5", "not a readable"))
    for path, text in cases:
        code, _, err = run_cli(capsys, "data-info", path)
        assert code != 0 and text in err and str(path) in err, err
        assert err.count("\n") == 1 and "Traceback" not in err, err


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda p: synthetic_dataset(p, 1000, "rl", 2, control_hz=25.0), "control_hz"),
        (
            lambda p: synthetic_dataset(
                p,
                1000,
                "rl",
                2,
                robot=RobotConfig(joint_names=("FR_HAA", "FR_HFE", "FR_KFE", "FL_HAA", "FL_HFE", "FL_KFE")),
            ),
            "robot.joint_names",
        ),
        (lambda p: synthetic_dataset(p, 1000, "rl", 2, robot=RobotConfig(kp=(5.0,) * 6)), "robot.hash"),
    ],
)
def test_misaligned_inputs_name_the_field_and_both_files(make, field, pair, tmp_path, capsys):
    other = make(tmp_path / "other.h5")
    before = {p: digest(p) for p in (pair[0], other)}
    out = tmp_path / "out.h5"
    code, _, err = run_cli(capsys, "merge", pair[0], other, "-o", out)
    assert code != 0 and f"field {field!r} differs" in err
    assert str(pair[0]) in err and str(other) in err
    assert not out.exists() and before == {p: digest(p) for p in before}


def test_nan_and_out_of_range_episodes_are_dropped_with_reasons(pair, tmp_path, capsys):
    bad = tmp_path / "bad_values.h5"
    shutil.copy(pair[0], bad)
    with h5py.File(bad, "a") as f:
        f["steps/states"][310, 3] = np.nan  # episode 1
        f["steps/actions"][905, 2] = 5.0  # episode 3: knee beyond its range
        f["steps/time"][1250] += 0.01  # episode 4: irregular time step
    out = tmp_path / "out.h5"
    code, stdout, _ = run_cli(capsys, "merge", bad, pair[1], "-o", out, "--json")
    report = json.loads(stdout)
    reasons = {d["episode"]: d["reason"] for d in report["dropped"]}
    assert code == 0 and set(reasons) == {1, 3, 4}
    assert "NaN" in reasons[1] and "joint range" in reasons[3] and "irregular time" in reasons[4]
    assert report["steps"] == 5000 - 900


def test_empty_dataset_is_refused(tmp_path, capsys):
    empty = DatasetWriter(tmp_path / "empty.h5", build_metadata(RobotConfig(), ControlRate(), {"kind": "rl"})).close()
    code, _, err = run_cli(capsys, "merge", empty, "-o", tmp_path / "out.h5")
    assert code != 0 and "no valid episodes" in err and not (tmp_path / "out.h5").exists()


def test_killed_job_keeps_finished_episodes_and_is_marked_incomplete(pair, tmp_path, capsys):
    writer = DatasetWriter(tmp_path / "killed.h5", build_metadata(RobotConfig(), ControlRate(), {"kind": "rl"}))
    with DatasetReader(pair[0]) as src:
        steps = {
            name: src.read(name, 0, 300)
            for name in (
                "states",
                "actions",
                "time",
                "base_pos",
                "base_quat",
                "foot_contact",
                "command",
                "terrain_height",
            )
        }
    writer.append_episode(steps, "rl", "flat", 1.0, 0)
    writer.file.close()  # the process dies here: no close()
    (killed,) = partial_paths(tmp_path / "killed.h5")
    assert not (tmp_path / "killed.h5").exists()
    code, _, err = run_cli(capsys, "merge", killed, pair[1], "-o", tmp_path / "out.h5")
    assert code != 0 and "incomplete" in err
    code, stdout, _ = run_cli(capsys, "data-info", killed, "--allow-incomplete", "--json")
    info = json.loads(stdout)
    assert code == 0 and info["complete"] is False and info["episodes"] == 1 and info["steps"] == 300


def test_output_equal_to_an_input_or_existing_is_refused(pair, tmp_path, capsys):
    before = digest(pair[0])
    code, _, err = run_cli(capsys, "merge", pair[0], pair[1], "-o", pair[0], "--overwrite")
    assert code != 0 and "also an input" in err and digest(pair[0]) == before
    out = tmp_path / "exists.h5"
    out.write_bytes(b"keep me")
    code, _, err = run_cli(capsys, "merge", *pair, "-o", out)
    assert code != 0 and "already exists" in err and out.read_bytes() == b"keep me"
    assert run_cli(capsys, "merge", *pair, "-o", out, "--overwrite")[0] == 0


def test_loader_histories_stay_inside_episodes_and_split_by_episode(pair):
    loader = DemoLoader(pair[0], split="all")
    obs, actions = loader.arrays()
    assert obs.shape == (3000, HISTORY * STATE_DIM) and actions.shape == (3000, 6)
    with DatasetReader(pair[0]) as reader:
        states = reader.read("states")
    expected = np.concatenate([histories_from_episode(states[s : s + 300]) for s in range(0, 3000, 300)])
    np.testing.assert_array_equal(obs, expected)
    train, val = DemoLoader(pair[0], "train", seed=3), DemoLoader(pair[0], "val", seed=3)
    assert len(train) == 2400 and len(val) == 600
    assert {e.index for e in train.episodes}.isdisjoint({e.index for e in val.episodes})
    assert train.split_record == val.split_record and len(train.split_record["val_episodes"]) == 2


def test_streaming_loader_yields_the_same_samples(pair):
    memory = DemoLoader(pair[0], split="all")
    stream = DemoLoader(pair[0], split="all", memory_budget=1e5)  # forces blocks of whole episodes
    assert stream.streaming and not memory.streaming
    a = np.concatenate([o for o, _ in memory.batches(256, shuffle=True, seed=1)])
    b = np.concatenate([o for o, _ in stream.batches(256, shuffle=True, seed=1)])
    assert a.shape == b.shape
    order = lambda x: x[np.lexsort(x.T[::-1])]  # noqa: E731
    np.testing.assert_array_equal(order(a), order(b))


def test_same_seed_same_data(tmp_path):
    a = synthetic_dataset(tmp_path / "a.h5", 1000, "rl", 5)
    b = synthetic_dataset(tmp_path / "b.h5", 1000, "rl", 5)
    with DatasetReader(a) as ra, DatasetReader(b) as rb:
        np.testing.assert_array_equal(ra.read("states"), rb.read("states"))


def test_arrays_digest_follows_the_arrays_not_the_metadata(pair, tmp_path):
    a, _ = pair
    relabelled, changed = tmp_path / "relabelled.h5", tmp_path / "changed.h5"
    shutil.copyfile(a, relabelled)
    shutil.copyfile(a, changed)
    with h5py.File(relabelled, "r+") as f:  # another code revision recorded the same data
        metadata = json.loads(f.attrs["metadata"])
        metadata["code_revision"] = "another"
        f.attrs["metadata"] = json.dumps(metadata)
    with h5py.File(changed, "r+") as f:
        f["steps"]["actions"][7, 2] += 1e-3
    with DatasetReader(a) as r, DatasetReader(relabelled) as r2, DatasetReader(changed) as r3:
        assert r.arrays_digest() == r2.arrays_digest() != r3.arrays_digest()
    assert digest(a) != digest(relabelled)


def test_first_swing_foot_from_rest_and_the_start_mode_warning():
    from biro_model.data.io import Episode
    from biro_model.data.merge import first_swing, start_mode_warning

    dt = 0.02
    time = np.concatenate([np.arange(50) * dt] * 3 + [np.arange(50) * dt + 5.0])
    contact = np.zeros((200, 2), dtype=np.uint8)
    contact[3:10] = (1, 1)  # episode 0: lands, then the left foot stays down: the right one swings
    contact[10:20] = (1, 0)
    contact[55:60] = (0, 1)  # episode 1: the left foot swings first
    contact[150:160] = (0, 1)  # episode 3 does not start from rest: not counted; episode 2 never single
    episodes = [Episode(i, 50 * i, 50, "rl", "flat", 0.3, i) for i in range(4)]
    assert first_swing(contact, time, episodes) == {"left": 1, "right": 1, "none": 1}
    per_source = {"rl": {"first_swing": {"left": 0, "right": 9, "none": 0}}}
    assert start_mode_warning(per_source) is None
    per_source["mpc"] = {"first_swing": {"left": 9, "right": 0, "none": 1}}
    warning = start_mode_warning(dict(sorted(per_source.items())))
    assert "mpc left, rl right" in warning and warning.endswith("`mpc-demos --first-swing right`")


def test_a_cell_the_controller_cannot_fill_is_reported_short(tmp_path):
    # The standing pose falls within a second, so no episode of 1.5 s survives to be kept.
    from biro_model.data.recorder import RecordConfig, record_demos
    from eval.controllers import StandController

    config = RecordConfig(
        speeds=(0.3,), terrains=("flat",), steps_per_cell=100, episode_s=1.5, num_envs=2, max_rounds=2
    )
    report = record_demos(lambda n, rate: StandController(), config, tmp_path / "stand.h5", {"kind": "stand"})
    assert report["steps"] == 0
    assert report["short_cells"] == ["flat@0.3: 0 of 100 steps (4 fallen episodes)"]
    assert DatasetReader(tmp_path / "stand.h5").metadata["record_report"]["short_cells"] == report["short_cells"]
    assert "action_noise_final" not in report["cells"][0]  # no back-off asked


def test_noise_backs_off_after_a_round_of_falls(tmp_path):
    from biro_model.data.recorder import RecordConfig, record_demos
    from eval.controllers import StandController

    config = RecordConfig(
        speeds=(0.3,), terrains=("flat",), steps_per_cell=100, episode_s=1.5, num_envs=2, max_rounds=2
    )
    config = replace(config, action_noise=0.04, noise_backoff_fall_rate=0.5)
    report = record_demos(lambda n, rate: StandController(), config, tmp_path / "stand.h5", {"kind": "stand"})
    assert report["cells"][0]["action_noise_final"] == pytest.approx(0.01)  # halved after each of 2 rounds
    with pytest.raises(ConfigError, match="noise_backoff_fall_rate"):
        RecordConfig(noise_backoff_fall_rate=1.0)


def test_merge_keeps_how_each_input_was_recorded_with_that_input(pair, tmp_path):
    merged = merge_datasets(list(pair), tmp_path / "merged.h5")
    meta = DatasetReader(merged.output).metadata
    inputs = meta["source"]["inputs"]
    assert [i["source"]["kind"] for i in inputs] == ["rl", "mpc"]
    assert all("action_noise" in i and "seeds" in i and "created" in i for i in inputs)
    assert "action_noise" not in meta and "record_report" not in meta  # not the first input's, as if all
    assert meta["created"] >= inputs[0]["created"]


def test_two_writers_to_one_path_one_wins_and_the_output_is_whole(pair, tmp_path):
    """Two merge processes started together on the same output: one wins, the other fails with one
    line, and the output reads back whole (checksums verified)."""
    import subprocess
    import sys

    out = tmp_path / "race.h5"
    argv = [sys.executable, "-m", "eval.cli", "merge", str(pair[0]), str(pair[1]), "-o", str(out)]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    loser = next(err for code, err in results if code == 2)
    assert loser.strip().count("\n") == 0 and "Traceback" not in loser and str(out) in loser
    with DatasetReader(out) as reader:
        reader.verify()
    assert not partial_paths(out)


def test_a_flipped_byte_is_caught_naming_the_array(pair, tmp_path, capsys):
    import shutil

    import h5py

    copy = tmp_path / "flipped.h5"
    shutil.copyfile(pair[0], copy)
    with h5py.File(copy, "r") as f:
        offset = f["steps"]["actions"].id.get_chunk_info(0).byte_offset
    with copy.open("r+b") as f:
        f.seek(offset + 40)
        byte = f.read(1)
        f.seek(offset + 40)
        f.write(bytes([byte[0] ^ 0xFF]))
    code, _, err = run_cli(capsys, "merge", copy, pair[1], "-o", tmp_path / "out.h5")
    assert code == 2 and "steps/actions is corrupt" in err and str(copy) in err
    assert not (tmp_path / "out.h5").exists()
