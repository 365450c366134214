"""Demo datasets as LeRobot v3.0 datasets (no video), and back.

Written with pyarrow alone (``lerobot`` need not be installed), in the layout ``LeRobotDataset``
reads from a local folder (lerobot 0.6, codebase v3.0):

    meta/info.json                           fps (the control rate), features, totals, path templates
    meta/stats.json                          per feature: min, max, mean, std, count, q01 .. q99
    meta/tasks.parquet                       task strings ("walk at 0.3 m/s on rough"), the pandas index
    meta/episodes/chunk-000/file-000.parquet one row per episode: length, global frame range, files
    meta/birodiff.json                       the dataset's own metadata (the contract) and episode table
    data/chunk-000/file-000.parquet          one row per control step

Frames: ``observation.state`` is the contract's state (30, names from its layout: the policy's
observation is the last five, which a LeRobot user asks for with ``delta_timestamps``), ``action``
the joint targets (6, the joint names), ``timestamp`` = frame_index / fps, and the recorder's other
step fields as ``birodiff.<field>`` (time, base pose, foot contact, command, terrain height).
An import reads the folder back into a dataset file with the same arrays (``arrays_digest``) and
metadata; it refuses a LeRobot dataset without ``meta/birodiff.json`` (no contract to check).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from biro_model.atomic import atomic_dir, json_text
from biro_model.data.io import EPISODE_FIELDS, STEP_FIELDS, DatasetError, DatasetReader, DatasetWriter

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
FILE_MB = 100  # data file size before the next file starts (LeRobot's default)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
# Project step field -> LeRobot feature
FEATURES = {
    "states": "observation.state",
    "actions": "action",
    **{name: f"birodiff.{name}" for name in STEP_FIELDS if name not in ("states", "actions")},
}
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
# The pandas schema of meta/tasks.parquet: LeRobot reads it with pandas and finds a task's string as
# the row's index, so "task" must be the index column (without this, a frame's task reads as a number).
_PANDAS_TASK_INDEX = json.dumps(
    {
        "index_columns": ["task"],
        "column_indexes": [
            {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": None}
        ],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "pandas_version": "2.3.3",
    }
)  # fmt: skip


def _task(terrain: str, speed: float) -> str:
    return f"walk at {speed:g} m/s on {terrain}"


def _features(meta: dict) -> dict:
    names = {
        "observation.state": [f"{f['name']}.{i}" for f in meta["state_layout"] for i in range(f["stop"] - f["start"])],
        "action": list(meta["robot"]["joint_names"]),
    }
    out = {}
    for name, (shape, dtype) in STEP_FIELDS.items():
        feature = FEATURES[name]
        out[feature] = {"dtype": dtype, "shape": list(shape or (1,)), "names": names.get(feature)}
    out["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for name in INDEX_FEATURES[1:]:
        out[name] = {"dtype": "int64", "shape": [1], "names": None}
    return out


def _column(array: np.ndarray):
    """(T,) -> a column; (T, n) -> a fixed-size list column of n."""
    import pyarrow as pa

    if array.ndim == 1:
        return pa.array(array)
    return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(array).reshape(-1)), array.shape[1])


def _stats(array: np.ndarray) -> dict:
    """LeRobot's per-feature statistics over all frames (population std)."""
    x = np.asarray(array, dtype=np.float64).reshape(len(array), -1)
    out = {
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
        "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(),
        "count": [len(x)],
    }
    for q, values in zip(QUANTILES, np.quantile(x, QUANTILES, axis=0), strict=True):
        out[f"q{round(q * 100):02d}"] = values.tolist()
    return out


def export_lerobot(source: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    """A demo dataset file -> a LeRobot v3.0 folder at ``out`` (written aside, renamed into place)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if Path(out).exists() and not overwrite:
        raise DatasetError(f"{out}: output already exists (pass --overwrite to replace it)")
    with DatasetReader(source) as reader:
        meta = reader.metadata
        episodes = reader.episodes()
        steps = {name: reader.read(name) for name in STEP_FIELDS}
    if not episodes:
        raise DatasetError(f"{source}: no episodes to export")
    fps = float(meta["control_hz"])
    tasks = sorted({_task(e.terrain, e.speed) for e in episodes})
    task_index = {t: i for i, t in enumerate(tasks)}
    lengths = np.array([e.length for e in episodes])
    order = np.concatenate([np.arange(e.start, e.start + e.length) for e in episodes])  # frames, episode order
    frame = np.concatenate([np.arange(n) for n in lengths])
    episode = np.repeat(np.arange(len(episodes)), lengths)
    columns = {FEATURES[name]: steps[name][order] for name in STEP_FIELDS}
    columns |= {
        "timestamp": (frame / fps).astype(np.float32),
        "frame_index": frame.astype(np.int64),
        "episode_index": episode.astype(np.int64),
        "index": np.arange(len(order), dtype=np.int64),
        "task_index": np.repeat([task_index[_task(e.terrain, e.speed)] for e in episodes], lengths).astype(np.int64),
    }
    row_bytes = sum(c[0].nbytes for c in columns.values())
    per_file = max(1, int(FILE_MB * 2**20 // row_bytes))  # frames per data file, cut at episode ends
    ends = np.cumsum(lengths)
    file_of = (ends - lengths) // per_file  # each episode's file: the one its first frame falls in
    features = _features(meta)
    with atomic_dir(out, overwrite) as root:
        for number in np.unique(file_of):
            chosen = np.flatnonzero(file_of == number)
            rows = slice(int(ends[chosen[0]] - lengths[chosen[0]]), int(ends[chosen[-1]]))
            data = pa.table({name: _column(values[rows]) for name, values in columns.items()})
            path = root / DATA_PATH.format(chunk_index=number // CHUNKS_SIZE, file_index=number % CHUNKS_SIZE)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(data, path)
        episode_rows = [
            {
                "episode_index": i,
                "tasks": [_task(e.terrain, e.speed)],
                "length": e.length,
                "data/chunk_index": int(file_of[i] // CHUNKS_SIZE),
                "data/file_index": int(file_of[i] % CHUNKS_SIZE),
                "dataset_from_index": int(ends[i] - e.length),
                "dataset_to_index": int(ends[i]),
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
            for i, e in enumerate(episodes)
        ]
        path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(episode_rows), path)
        tasks_table = pa.table({"task_index": np.arange(len(tasks), dtype=np.int64), "task": tasks})
        pq.write_table(tasks_table.replace_schema_metadata({"pandas": _PANDAS_TASK_INDEX}), root / "meta/tasks.parquet")
        (root / "meta/stats.json").write_text(json_text({k: _stats(v) for k, v in columns.items()}) + "\n")
        info = {
            "codebase_version": CODEBASE_VERSION,
            "fps": fps,
            "features": features,
            "total_episodes": len(episodes),
            "total_frames": len(order),
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": FILE_MB,
            "video_files_size_in_mb": 200,
            "data_path": DATA_PATH,
            "video_path": None,
            "robot_type": meta["robot"]["name"],
            "splits": {"train": f"0:{len(episodes)}"},
        }
        (root / "meta/info.json").write_text(json_text(info) + "\n")
        episode_table = {name: [getattr(e, name) for e in episodes] for name in EPISODE_FIELDS}
        own = {"metadata": meta, "episodes": episode_table, "features": FEATURES}
        (root / "meta/birodiff.json").write_text(json_text(own) + "\n")
    return {"output": str(out), "episodes": len(episodes), "frames": len(order), "tasks": len(tasks),
            "data_files": len(np.unique(file_of)), "fps": fps}  # fmt: skip


def _read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise DatasetError(f"{path}: missing ({what})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not valid JSON ({error.msg}, line {error.lineno})") from None


def _array(column, shape: tuple[int, ...], dtype: str) -> np.ndarray:
    """A Parquet column (scalars or fixed-size / variable lists) -> (T, *shape) of ``dtype``."""
    import pyarrow.compute as pc

    if shape:
        column = pc.list_flatten(column)
    values = column.to_numpy(zero_copy_only=False)
    return values.reshape(-1, *shape).astype(dtype, copy=False)


def import_lerobot(folder: str | Path, out: str | Path, overwrite: bool = False) -> dict:
    """A LeRobot v3.0 folder written by ``export_lerobot`` -> a demo dataset file at ``out``."""
    import pyarrow.parquet as pq

    root = Path(folder)
    info = _read_json(root / "meta/info.json", "a LeRobot dataset has meta/info.json")
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise DatasetError(f"{root}: LeRobot codebase {info.get('codebase_version')!r}, expected {CODEBASE_VERSION!r}")
    own = _read_json(root / "meta/birodiff.json", "not exported by birodiff: no contract to import it under")
    meta, table = own["metadata"], own["episodes"]
    files = sorted((root / "data").glob("*/*.parquet"))
    if not files:
        raise DatasetError(f"{root}/data: no Parquet files")
    missing = [FEATURES[name] for name in STEP_FIELDS if FEATURES[name] not in info["features"]]
    if missing:
        raise DatasetError(f"{root}/meta/info.json: features {missing} missing")
    parts = [pq.read_table(path, columns=[*FEATURES.values(), "episode_index", "frame_index"]) for path in files]
    steps = {
        name: np.concatenate([_array(p[FEATURES[name]], shape, dtype) for p in parts])
        for name, (shape, dtype) in STEP_FIELDS.items()
    }
    episode = np.concatenate([p["episode_index"].to_numpy() for p in parts])
    lengths = np.asarray(table["length"])
    if len(episode) != info["total_frames"] or len(episode) != lengths.sum():
        raise DatasetError(
            f"{root}: {len(episode)} frames in data/, info.json says {info['total_frames']}, "
            f"the episode table {int(lengths.sum())}"
        )
    if not np.array_equal(episode, np.repeat(np.arange(len(lengths)), lengths)):
        raise DatasetError(f"{root}: frames are not in episode order with the episode table's lengths")
    writer = DatasetWriter(out, meta, overwrite=overwrite)  # the exported file's metadata, as it was
    try:
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        columns = [table[name] for name in EPISODE_FIELDS[2:]]  # source, terrain, speed, seed
        writer.append_block(
            steps, [(int(s), int(n), *row) for s, n, *row in zip(starts, lengths, *columns, strict=True)]
        )
        path = writer.close()
    except BaseException:
        writer.abort()
        raise
    return {"output": str(path), "episodes": len(lengths), "frames": int(lengths.sum()), "fps": info["fps"]}
