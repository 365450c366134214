"""Bad datasets and faults, as a user meets them: every case is refused (or its bad episodes dropped)
with one line naming the problem, leaves no output, and never touches an input."""

import hashlib
import json
import shutil

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from biro_model.data.io import EPISODE_FIELDS, STEP_FIELDS
from biro_model.data.synthetic import synthetic_dataset
from eval.cli import main


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trust")
    return synthetic_dataset(folder / "a.h5", 3000, "rl", 0, episode_steps=300), synthetic_dataset(
        folder / "b.h5", 3000, "mpc", 1, episode_steps=300
    )


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def edit_metadata(**changes):
    def edit(path):
        with h5py.File(path, "a") as f:
            meta = json.loads(f.attrs["metadata"])
            for dotted, value in changes.items():
                node = meta
                *parents, last = dotted.split(".")
                for part in parents:
                    node = node[part]
                node[last] = value
            f.attrs["metadata"] = json.dumps(meta)

    return edit


def edit_array(group, name, index, value):
    def edit(path):
        with h5py.File(path, "a") as f:
            f[group][name][index] = value

    return edit


def remove_metadata(dotted):
    def edit(path):
        with h5py.File(path, "a") as f:
            meta = json.loads(f.attrs["metadata"])
            node = meta
            *parents, last = dotted.split(".")
            for part in parents:
                node = node[part]
            del node[last]
            f.attrs["metadata"] = json.dumps(meta)

    return edit


def widen_and_exceed(path):
    edit_metadata(**{"robot.joint_upper": [50.0] * 6})(path)
    edit_array("steps", "actions", 10, np.full(6, 50.0, dtype=np.float32))(path)


# case -> (edit of a copy of input a, text the one-line error or the drop reason must contain)
REFUSED = {
    "schema_version_99": (edit_metadata(schema_version=99), "schema_version"),
    "other_robot_hash": (edit_metadata(**{"robot.hash": "0" * 64}), "robot.hash"),
    "history_10": (edit_metadata(history=10), "history"),
    "control_hz_zero": (edit_metadata(control_hz=0), "control_hz"),
    "control_hz_string": (edit_metadata(control_hz="fifty"), "control_hz"),
    "short_joint_lower": (edit_metadata(**{"robot.joint_lower": [0.0, 1.0]}), "joint_lower"),
    "no_control_hz": (remove_metadata("control_hz"), "control_hz"),
    "no_robot_hash": (remove_metadata("robot.hash"), "robot.hash"),
    "no_schema_version": (remove_metadata("schema_version"), "schema_version"),
}
DROPPED = {
    "nan_state": (edit_array("steps", "states", 5, np.full(30, np.nan, dtype=np.float32)), "NaN"),
    "inf_action": (edit_array("steps", "actions", 7, np.full(6, np.inf, dtype=np.float32)), "NaN/Inf"),
    "widened_range_50_rad": (widen_and_exceed, "outside the joint range"),
    "negative_length": (edit_array("episodes", "length", 2, -5), "episode length -5"),
    "duplicate_episode": (edit_array("episodes", "start", 3, 600), "duplicate of episode 2"),
    "overlapping_episode": (edit_array("episodes", "start", 4, 1150), "overlaps episode 3"),
}


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def prepared(source, tmp_path, edit):
    bad = tmp_path / "bad.h5"
    shutil.copyfile(source[0], bad)
    edit(bad)
    return bad, {p: digest(p) for p in (bad, source[1])}


@pytest.mark.parametrize("case", sorted(REFUSED))
@pytest.mark.parametrize("command", ["merge", "train", "data-info"])
def test_misaligned_metadata_is_refused_everywhere(case, command, source, tmp_path, capsys):
    edit, text = REFUSED[case]
    bad, before = prepared(source, tmp_path, edit)
    out = tmp_path / "out"
    argv = {
        "merge": ["merge", bad, source[1], "-o", out],
        "train": ["train", "--data", bad, "--epochs", "1", "--out", out],
        "data-info": ["data-info", bad],
    }[command]
    code, _, err = run(capsys, *argv)
    assert code == 2 and text in err and str(bad) in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists() and before == {p: digest(p) for p in before}


@pytest.mark.parametrize("case", sorted(DROPPED))
def test_bad_episodes_are_dropped_by_merge_and_refused_by_train(case, source, tmp_path, capsys):
    edit, text = DROPPED[case]
    bad, before = prepared(source, tmp_path, edit)
    code, out, _ = run(capsys, "merge", bad, source[1], "-o", tmp_path / "merged.h5", "--json")
    report = json.loads(out)
    assert code == 0 and any(text in d["reason"] for d in report["dropped"]), report["dropped"]
    code, _, err = run(capsys, "train", "--data", bad, "--epochs", "1", "--out", tmp_path / "run")
    assert code == 2 and text in err and err.count("\n") == 1 and not (tmp_path / "run").exists()
    code, _, err = run(capsys, "merge", bad, source[1], "-o", tmp_path / "strict.h5", "--strict")
    assert code == 2 and "strict" in err and text in err and not (tmp_path / "strict.h5").exists(), err
    assert before == {p: digest(p) for p in before}


def test_the_same_input_twice_or_through_a_link_is_refused(source, tmp_path, capsys):
    link = tmp_path / "link.h5"
    link.symlink_to(source[0])
    for inputs in ([source[0], source[0]], [source[0], link]):
        code, _, err = run(capsys, "merge", *inputs, "-o", tmp_path / "out.h5")
        assert code == 2 and "given twice" in err and not (tmp_path / "out.h5").exists()


def test_train_refuses_a_dataset_too_small_to_validate(tmp_path, capsys):
    tiny = synthetic_dataset(tmp_path / "tiny.h5", 600, "rl", 0, episode_steps=300)  # two episodes
    code, _, err = run(capsys, "train", "--data", tiny, "--epochs", "1", "--out", tmp_path / "run")
    assert code == 2 and "too few for a validation split" in err and "at least 3" in err
    assert not (tmp_path / "run").exists()


def test_unwritable_outputs_are_one_line(source, tmp_path, capsys):
    folder = tmp_path / "a_folder.h5"
    folder.mkdir()
    code, _, err = run(capsys, "merge", *source, "-o", folder, "--overwrite")
    assert code == 2 and "is a folder" in err
    not_a_folder = tmp_path / "file.txt"
    not_a_folder.write_text("x")  # (chmod cannot lock out root, which CI runs as)
    code, _, err = run(capsys, "merge", *source, "-o", not_a_folder / "out.h5")
    assert code == 2 and "cannot write" in err and "Traceback" not in err and err.count("\n") == 1


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    array=st.sampled_from([("steps", n) for n in STEP_FIELDS] + [("episodes", n) for n in ("start", "length")]),
    at=st.integers(0, 200),
)
def test_a_flipped_byte_in_any_array_is_caught_naming_it(source, tmp_path, array, at):
    group, name = array
    bad = tmp_path / f"flip_{group}_{name}_{at}.h5"
    shutil.copyfile(source[0], bad)
    with h5py.File(bad, "r") as f:
        info = f[group][name].id.get_chunk_info(0)
    with bad.open("r+b") as f:
        f.seek(info.byte_offset + at % max(info.size - 4, 1))
        byte = f.read(1)
        f.seek(-1, 1)
        f.write(bytes([byte[0] ^ 0x5A]))
    from biro_model.data.io import DatasetError, DatasetReader

    # the episode table is read on opening, the steps by verify
    with pytest.raises(DatasetError, match=f"{group}/{name} is corrupt"), DatasetReader(bad) as reader:
        reader.verify()
    assert EPISODE_FIELDS  # the table columns are checksummed too (start, length above)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(keep=st.floats(0.0, 0.995))
def test_a_truncated_file_is_refused_by_every_reader(source, tmp_path, capsys, keep):
    """A file cut short (a copy interrupted, a full disk): one line naming the file from merge,
    data-info and train, no output, the inputs untouched."""
    bad = tmp_path / f"cut_{keep:.4f}.h5"
    data = source[0].read_bytes()
    bad.write_bytes(data[: int(len(data) * keep)])
    before = {p: digest(p) for p in (bad, source[1])}
    out = tmp_path / f"out_{keep:.4f}"
    for argv in (
        ["merge", bad, source[1], "-o", out],
        ["data-info", bad],
        ["train", "--data", bad, "--epochs", "1", "--out", out],
    ):
        code, _, err = run(capsys, *argv)
        assert code == 2 and str(bad) in err and err.count("\n") == 1 and "Traceback" not in err, (argv, err)
        assert not out.exists()
    assert before == {p: digest(p) for p in before}


def test_a_killed_recording_keeps_its_cells_and_resumes_to_the_same_arrays(tmp_path):
    """kill -9 during the second of three cells, then --resume: the file equals an uninterrupted run's."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from biro_model.data.io import DatasetReader, partial_paths

    argv = [sys.executable, "-m", "eval.cli", "rl-demos", "--terrains", "flat,slope:deg=5.7,slope:deg=10.2"]
    argv += ["--speeds", "1.0", "--steps", "400", "--episode-s", "2", "--envs", "4", "--seed", "3"]
    whole, resumed = tmp_path / "whole.h5", tmp_path / "resumed.h5"
    subprocess.run([*argv, "--out", str(whole), "--json"], check=True, capture_output=True)
    proc = subprocess.Popen([*argv, "--out", str(resumed)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen, deadline = b"", time.time() + 300
    while b"1/3" not in seen and time.time() < deadline:  # the progress bar: the first cell is written
        seen += os.read(proc.stderr.fileno(), 4096)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    (partial,) = partial_paths(resumed)
    with DatasetReader(partial, allow_incomplete=True) as reader:
        assert not reader.metadata["complete"] and 1 <= len(reader.metadata["record_cells"]) < 3
    subprocess.run([*argv, "--out", str(resumed), "--resume", "--json"], check=True, capture_output=True)
    assert not partial_paths(resumed)
    with DatasetReader(whole) as a, DatasetReader(resumed) as b:
        for name in STEP_FIELDS:
            np.testing.assert_array_equal(a.read(name), b.read(name))
        assert [vars(e) for e in a.episodes()] == [vars(e) for e in b.episodes()]


def test_an_interrupted_training_resumes_to_the_uninterrupted_weights(tmp_path):
    """Ctrl-C (SIGINT) during training: one line naming the resume command, then the end by SIGINT
    (the shell's 130, and a calling script stops), wherever the interrupt landed; the last
    checkpoint intact; --resume then ends with the same weights as a run never interrupted."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import torch

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    argv = [sys.executable, "-m", "eval.cli", "train", "--data", str(data), "--epochs", "40", "--batch", "500"]
    argv += ["--save-every", "1", "--seed", "2"]
    subprocess.run([*argv, "--out", str(tmp_path / "whole"), "--json"], check=True, capture_output=True)
    cut = tmp_path / "cut"
    # SIGINT as a terminal sends it (a job started in the background inherits it ignored)
    default_sigint = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    proc = subprocess.Popen(
        [*argv, "--out", str(cut)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    deadline = time.time() + 120
    while not (cut / "latest.pt").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    lines = [line for line in err.splitlines() if "train diffusion" not in line and line.strip()]
    ended = proc.returncode == -signal.SIGINT
    assert ended and len(lines) == 1 and "the same command with --continue" in lines[0], (proc.returncode, err)
    kept = json.loads(torch.load(cut / "latest.pt", weights_only=True)["info_json"])
    assert 1 <= kept["epoch"] < 40 and "Traceback" not in err, (kept["epoch"], err)  # stopped part-way, last save whole
    subprocess.run([*argv, "--out", str(cut), "--continue", "--json"], check=True)  # as the line says
    a = torch.load(tmp_path / "whole" / "latest.pt", weights_only=True)
    b = torch.load(cut / "latest.pt", weights_only=True)
    for part in ("model", "ema"):
        for name, tensor in a[part].items():
            assert torch.equal(tensor, b[part][name]), (part, name)


def test_a_diverging_training_stops_without_a_non_finite_checkpoint(tmp_path, capsys):
    import torch

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    out = tmp_path / "run"
    code, _, err = run(
        capsys, "train", "--data", data, "--epochs", "30", "--batch", "500", "--lr", "1e12", "--out", out
    )
    assert code == 2 and "training loss is" in err and "no checkpoint written from it" in err, err
    for path in out.glob("*.pt"):  # a checkpoint of an epoch before the divergence is finite
        payload = torch.load(path, weights_only=True)
        assert all(torch.isfinite(t).all() for t in payload["model"].values()), path
