"""LeRobot v3 export and import: the layout LeRobotDataset reads, the same arrays back, bad folders
refused with the reason, and nothing half-written left behind."""

import json
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

from biro_model.data import lerobot
from biro_model.data.io import DatasetError, DatasetReader
from biro_model.data.merge import merge_datasets
from biro_model.data.synthetic import synthetic_dataset
from eval.cli import main


@pytest.fixture
def demos(tmp_path):
    """Two sources, 14 episodes of unequal lengths, merged (as a user's training data)."""
    a = synthetic_dataset(tmp_path / "rl.h5", 2400, "rl", 0, episode_steps=300)
    b = synthetic_dataset(tmp_path / "mpc.h5", 1000, "mpc", 1, episode_steps=170)
    merge_datasets([a, b], tmp_path / "merged.h5")
    return tmp_path / "merged.h5"


def test_export_then_import_gives_the_same_arrays_and_metadata(demos, tmp_path, monkeypatch):
    monkeypatch.setattr(lerobot, "FILE_MB", 0.2)  # several data files, cut at episode ends
    summary = lerobot.export_lerobot(demos, tmp_path / "lr")
    assert summary["data_files"] > 1
    back = lerobot.import_lerobot(tmp_path / "lr", tmp_path / "back.h5")
    with DatasetReader(demos) as a, DatasetReader(back["output"]) as b:
        assert a.arrays_digest() == b.arrays_digest()
        assert a.metadata == b.metadata
        total, episodes = a.total_steps, a.episodes()
    info = json.loads((tmp_path / "lr/meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 50.0
    assert info["total_frames"] == total and info["total_episodes"] == len(episodes)
    assert info["features"]["action"]["names"] == ["FL_HAA", "FL_HFE", "FL_KFE", "FR_HAA", "FR_HFE", "FR_KFE"]
    assert info["features"]["observation.state"]["shape"] == [30]
    # every frame row: global index, episode and frame index, timestamp = frame / fps
    files = sorted((tmp_path / "lr/data").glob("*/*.parquet"))
    rows = [pq.read_table(f) for f in files]
    index = np.concatenate([r["index"].to_numpy() for r in rows])
    np.testing.assert_array_equal(index, np.arange(total))
    frames = np.concatenate([r["frame_index"].to_numpy() for r in rows])
    stamps = np.concatenate([r["timestamp"].to_numpy() for r in rows])
    np.testing.assert_allclose(stamps, frames / 50.0, atol=1e-6)
    table = pq.read_table(tmp_path / "lr/meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [r["length"] for r in table] == [e.length for e in episodes]
    for r in table:  # each episode's rows are in the data file its row names
        name = lerobot.DATA_PATH.format(chunk_index=r["data/chunk_index"], file_index=r["data/file_index"])
        ids = pq.read_table(tmp_path / "lr" / name)["episode_index"].to_numpy()
        assert (ids == r["episode_index"]).sum() == r["length"]
    tasks = pq.read_table(tmp_path / "lr/meta/tasks.parquet")
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]  # LeRobot's task lookup


def test_bad_folders_are_refused_with_the_reason(demos, tmp_path, monkeypatch):
    monkeypatch.setattr(lerobot, "FILE_MB", 0.2)
    lerobot.export_lerobot(demos, tmp_path / "lr")
    with pytest.raises(DatasetError, match="output already exists"):
        lerobot.export_lerobot(demos, tmp_path / "lr")
    (tmp_path / "lr/meta/birodiff.json").rename(tmp_path / "own.json")
    with pytest.raises(DatasetError, match="not exported by birodiff"):
        lerobot.import_lerobot(tmp_path / "lr", tmp_path / "x.h5")
    (tmp_path / "own.json").rename(tmp_path / "lr/meta/birodiff.json")
    sorted((tmp_path / "lr/data").glob("*/*.parquet"))[-1].unlink()  # a lost data file
    with pytest.raises(DatasetError, match="frames in data/"):
        lerobot.import_lerobot(tmp_path / "lr", tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_a_failed_export_leaves_nothing(demos, tmp_path, monkeypatch):
    def broken(values):
        raise RuntimeError("disk full")

    monkeypatch.setattr(lerobot, "_stats", broken)
    with pytest.raises(RuntimeError):
        lerobot.export_lerobot(demos, tmp_path / "lr")
    assert not (tmp_path / "lr").exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".lr")]


def test_lerobot_reads_the_export(demos, tmp_path, monkeypatch):
    """LeRobot's own dataset class (when installed; lerobot >= 0.5 needs Python 3.12, so it is not
    part of this project's environment) reads the frames, the tasks and the episode ranges."""
    dataset_module = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    lerobot.export_lerobot(demos, tmp_path / "lr")
    dataset = dataset_module.LeRobotDataset("local/birodiff", root=tmp_path / "lr")
    with DatasetReader(demos) as reader:
        states, actions, episodes = reader.read("states"), reader.read("actions"), reader.episodes()
    assert len(dataset) == len(states)
    for i in (0, episodes[1].start, len(states) - 1):
        item = dataset[i]
        np.testing.assert_array_equal(item["observation.state"].numpy(), states[i])
        np.testing.assert_array_equal(item["action"].numpy(), actions[i])
    assert dataset[0]["task"] == lerobot._task(episodes[0].terrain, episodes[0].speed)


def test_the_data_commands(demos, tmp_path, capsys):
    out = tmp_path / "lr"
    assert main(["export-data", str(demos), "--format", "lerobot", "-o", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 3400
    assert main(["export-data", str(demos), "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["import-data", str(out), "-o", str(tmp_path / "back.h5")]) == 0
    assert main(["import-data", str(demos), "-o", str(tmp_path / "x.h5")]) == 2
    assert "meta/info.json: missing" in capsys.readouterr().err


def test_artefacts_get_the_usual_permissions(demos, tmp_path):
    """Written aside by mkstemp/mkdtemp (0600/0700), an artefact ends with the permissions any new
    file or folder gets under the umask: a dataset, a LeRobot folder and a JSON others can read."""
    from biro_model.atomic import write_json

    mask = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        lerobot.export_lerobot(demos, tmp_path / "lr")
        lerobot.import_lerobot(tmp_path / "lr", tmp_path / "back.h5")
    finally:
        os.umask(mask)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "back.h5").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "lr").stat().st_mode & 0o777 == 0o755
