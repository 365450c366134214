"""Demo datasets on disk: one HDF5 file (h5py), one writer, one reader.

Why HDF5: one self-describing file per dataset with chunked, compressed, resizable arrays, so a
teacher appends episode by episode and a killed job keeps what it finished; readers slice any
step range without loading the file (streaming for data larger than memory); JSON metadata in an
attribute, readable from any language. (Parquet is columnar but
awkward for (T, 30) arrays appended live; Zarr is a directory of many files.)

Layout:
    attrs["metadata"]          JSON (biro_model.data.schema.build_metadata), "complete" flips to true at close
    steps/<field>              (T_total, ...) concatenated over episodes, float32 unless noted
        states (30), actions (6), time (s, float64), base_pos (3), base_quat (4, wxyz),
        foot_contact (2, uint8), command (3), terrain_height ()
    episodes/start, length     (E,) int64: steps/<field>[start:start+length] is episode e
    episodes/source, terrain   (E,) strings;  episodes/speed (E,) commanded vx;  episodes/seed (E,)

A writer writes a unique ``.<out>.<random>.partial`` beside ``<out>``; when closed cleanly it
reopens the finished file, checks it (structure, every array against its checksum) and moves it
into place: with ``overwrite`` by an atomic rename, without it by an exclusive link, so of two
writers to one path one wins and the other fails with one line; the output is never corrupt. A
killed job leaves only its ``.partial`` (complete = false), readable with ``allow_incomplete``.
Every array carries HDF5's fletcher32 checksum, verified whenever it is read: a flipped byte gives
an error naming the array.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from biro_model.atomic import usual_permissions
from biro_model.contract import ACTION_DIM, STATE_DIM
from biro_model.data.schema import REQUIRED, get_field
from biro_model.errors import ConfigError

STEP_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    "states": ((STATE_DIM,), "float32"),
    "actions": ((ACTION_DIM,), "float32"),
    "time": ((), "float64"),
    "base_pos": ((3,), "float32"),
    "base_quat": ((4,), "float32"),
    "foot_contact": ((2,), "uint8"),
    "command": ((3,), "float32"),
    "terrain_height": ((), "float32"),
}
EPISODE_FIELDS = ("start", "length", "source", "terrain", "speed", "seed")
CHUNK = 4096


class DatasetError(ConfigError):
    """A dataset file is unreadable, incomplete, or holds values that break the contract."""


def partial_paths(path: Path) -> list[Path]:
    """The partial files writers of ``path`` left (a killed job's), the most recently written last."""
    found = []
    for partial in path.parent.glob(f".{path.name}.*.partial"):
        try:
            found.append((partial.stat().st_mtime_ns, partial.name, partial))
        except FileNotFoundError:  # its writer finished meanwhile
            continue
    return [partial for *_, partial in sorted(found)]


def discard_partials(path: Path) -> None:
    """Remove the partial files killed writers of ``path`` left. For a job that owns ``path``'s
    folder (a DAgger round) and starts ``path`` again from nothing."""
    for partial in partial_paths(path):
        partial.unlink(missing_ok=True)


class DatasetWriter:
    """Append episodes; ``close()`` marks the file complete and moves it into place."""

    def __init__(self, path: str | Path, metadata: dict, overwrite: bool = False):
        self.path, self.overwrite = Path(path), overwrite
        if self.path.is_dir():
            raise DatasetError(f"{self.path}: is a folder; expected a dataset file path")
        if self.path.exists() and not overwrite:
            raise DatasetError(f"{self.path}: output already exists (pass --overwrite to replace it)")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".partial")
        except OSError as error:
            raise DatasetError(f"{self.path}: cannot write in {self.path.parent} ({error.strerror})") from None
        os.close(fd)
        self.tmp = Path(name)
        self.check_s = 0.0
        self.metadata = dict(metadata, complete=False)
        self.file = h5py.File(self.tmp, "w")
        self.file.attrs["metadata"] = json.dumps(self.metadata)
        steps = self.file.create_group("steps")
        for name, (shape, dtype) in STEP_FIELDS.items():
            steps.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(CHUNK, *shape),
                compression="lzf",
                fletcher32=True,
            )
        episodes = self.file.create_group("episodes")
        for name in ("start", "length", "seed"):
            episodes.create_dataset(name, shape=(0,), maxshape=(None,), dtype="int64", chunks=(1024,), fletcher32=True)
        episodes.create_dataset("speed", shape=(0,), maxshape=(None,), dtype="float64", chunks=(1024,), fletcher32=True)
        for name in ("source", "terrain"):
            episodes.create_dataset(name, shape=(0,), maxshape=(None,), dtype=h5py.string_dtype(), chunks=(1024,))
        self.steps = 0
        self.episodes = 0

    @classmethod
    def reopen(cls, partial: Path, path: str | Path, metadata: dict, overwrite: bool = False) -> DatasetWriter:
        """Continue a killed writer's partial file of ``path``: its metadata must equal ``metadata``
        (its creation time and progress aside), so the resumed job is the same job."""
        self = cls.__new__(cls)
        self.path, self.overwrite, self.tmp = Path(path), overwrite, Path(partial)
        if self.path.exists() and not overwrite:
            raise DatasetError(f"{self.path}: output already exists (pass --overwrite to replace it)")
        try:
            self.file = h5py.File(self.tmp, "a")
            stored = json.loads(self.file.attrs["metadata"])
        except (OSError, KeyError, json.JSONDecodeError) as error:
            raise DatasetError(f"{self.tmp}: not a resumable partial dataset ({error})") from None
        skip = {"created", "complete", "record_cells"}
        fresh = json.loads(json.dumps(metadata))  # as stored: tuples read back as lists
        changed = sorted(k for k in set(stored) | set(fresh) if k not in skip and stored.get(k) != fresh.get(k))
        if changed:
            self.file.close()
            raise DatasetError(f"{self.tmp}: recorded with other settings ({', '.join(changed)}); cannot resume")
        self.metadata = stored
        self.steps = len(self.file["steps"]["states"])
        self.episodes = len(self.file["episodes"]["start"])
        return self

    def set_metadata(self, **fields) -> None:
        """Update the metadata in the file now (progress a resumed job reads back)."""
        self.metadata.update(fields)
        self.file.attrs["metadata"] = json.dumps(self.metadata)
        self.file.flush()

    def keep(self) -> Path:
        """Close without completing: the partial file stays (complete = false), for --resume."""
        if self.file.id.valid:
            self.file.close()
        return self.tmp

    def append_episode(self, steps: dict[str, np.ndarray], source: str, terrain: str, speed: float, seed: int) -> None:
        length = len(steps["states"])
        if length == 0:
            raise DatasetError(f"{self.path}: refusing to append an empty episode")
        for name, (shape, _) in STEP_FIELDS.items():
            if name not in steps:
                raise DatasetError(f"{self.path}: episode is missing step field {name!r}")
            if np.shape(steps[name]) != (length, *shape):
                raise DatasetError(
                    f"{self.path}: step field {name!r} expected shape {(length, *shape)}, found {np.shape(steps[name])}"
                )
        self.append_block(steps, [(self.steps, length, source, terrain, speed, seed)])

    def append_block(self, steps: dict[str, np.ndarray], episodes: list[tuple]) -> None:
        """Append many episodes at once: steps concatenated, episode rows (start, length, ...)."""
        n = len(steps["states"])
        for name in STEP_FIELDS:
            data = self.file["steps"][name]
            data.resize(self.steps + n, axis=0)
            data[self.steps :] = steps[name]
        group = self.file["episodes"]
        e = len(episodes)
        columns = list(zip(*episodes, strict=True))
        for name, column in zip(EPISODE_FIELDS, columns, strict=True):
            group[name].resize(self.episodes + e, axis=0)
            group[name][self.episodes :] = np.asarray(column, dtype=object if name in ("source", "terrain") else None)
        self.steps += n
        self.episodes += e
        self.file.flush()  # a killed job keeps every finished episode

    def close(self, extra_metadata: dict | None = None) -> Path:
        self.metadata.update(extra_metadata or {})
        self.metadata.update(complete=True, episodes=self.episodes, steps=self.steps)
        self.file.attrs["metadata"] = json.dumps(self.metadata)
        self.file.close()
        started = time.perf_counter()
        try:
            with DatasetReader(self.tmp) as check:  # the finished file, reopened: structure and checksums
                check.verify()
        except DatasetError:
            self.abort()
            raise
        self.check_s = time.perf_counter() - started  # the read-back check's share of closing
        usual_permissions(self.tmp)
        if self.overwrite:
            os.replace(self.tmp, self.path)
            return self.path
        try:
            os.link(self.tmp, self.path)  # exclusive: fails when another writer finished first
        except FileExistsError:
            self.abort()
            raise DatasetError(
                f"{self.path}: written by another job meanwhile; this job's output was discarded"
            ) from None
        self.tmp.unlink()
        return self.path

    def abort(self) -> None:
        """Remove the partial file (a failed job leaves nothing that looks complete)."""
        if self.file.id.valid:
            self.file.close()
        self.tmp.unlink(missing_ok=True)


@dataclass
class Episode:
    index: int
    start: int
    length: int
    source: str
    terrain: str
    speed: float
    seed: int


class DatasetReader:
    """Open a dataset read-only and validate its structure; arrays are read lazily."""

    def __init__(self, path: str | Path, allow_incomplete: bool = False):
        self.path = Path(path)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise DatasetError(f"{self.path}: a folder, expected a dataset file (.h5)")
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as error:
            reason = " ".join(str(error).split())  # HDF5's messages run over several lines
            raise DatasetError(f"{self.path}: not a readable HDF5 dataset (truncated or corrupt): {reason}") from error
        try:
            self.metadata = json.loads(self.file.attrs["metadata"])
        except (KeyError, json.JSONDecodeError, TypeError) as error:
            self.file.close()
            raise DatasetError(f"{self.path}: missing or unreadable metadata attribute") from error
        for name in REQUIRED:
            try:
                get_field(self.metadata, name)
            except KeyError:
                self.file.close()
                raise DatasetError(f"{self.path}: metadata field {name!r} is missing") from None
        if not self.metadata["complete"] and not allow_incomplete:
            self.file.close()
            raise DatasetError(f"{self.path}: dataset is incomplete (its job was killed or failed before closing)")
        self._check_structure()

    def _check_structure(self) -> None:
        try:
            steps, episodes = self.file["steps"], self.file["episodes"]
            total = len(steps["states"])
            for name, (shape, _) in STEP_FIELDS.items():
                if steps[name].shape != (total, *shape):
                    raise DatasetError(
                        f"{self.path}: steps/{name} expected shape {(total, *shape)}, found {steps[name].shape}"
                    )
            lengths = {name: len(episodes[name]) for name in EPISODE_FIELDS}
        except KeyError as error:
            raise DatasetError(f"{self.path}: missing array {error}") from None
        if len(set(lengths.values())) != 1:
            raise DatasetError(f"{self.path}: episode table columns differ in length: {lengths}")
        start, length = self._column("start"), self._column("length")
        if len(start) and (start.min() < 0 or (start + length).max() > total):
            raise DatasetError(f"{self.path}: episode table points outside the {total} steps")
        self.total_steps = total

    @property
    def num_episodes(self) -> int:
        return len(self.file["episodes"]["start"])

    def episodes(self) -> list[Episode]:
        cols = [self._column(name) for name in EPISODE_FIELDS]
        return [
            Episode(i, int(s), int(n), _str(src), _str(ter), float(v), int(seed))
            for i, (s, n, src, ter, v, seed) in enumerate(zip(*cols, strict=True))
        ]

    def _column(self, name: str) -> np.ndarray:
        try:
            return self.file["episodes"][name][:]
        except OSError as error:
            raise DatasetError(f"{self.path}: episodes/{name} is corrupt (checksum or read failure: {error})") from None

    def read(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        try:
            return self.file["steps"][name][start:stop]
        except OSError as error:  # a fletcher32 mismatch or an unreadable block
            raise DatasetError(f"{self.path}: steps/{name} is corrupt (checksum or read failure: {error})") from None

    def verify(self, chunk: int = 1 << 18) -> None:
        """Read every array once: each block is checked against its checksum as it is read."""
        for group, names in (("steps", STEP_FIELDS), ("episodes", EPISODE_FIELDS)):
            for name in names:
                array = self.file[group][name]
                try:
                    for start in range(0, len(array), chunk):
                        array[start : start + chunk]
                except OSError as error:
                    raise DatasetError(
                        f"{self.path}: {group}/{name} is corrupt (checksum or read failure: {error})"
                    ) from None

    def arrays_digest(self, chunk: int = 1 << 16) -> str:
        """sha256 (16 hex digits) of every step and episode array (names, dtypes, shapes, bytes) and
        not the metadata: equal for equal data, whatever code revision or date recorded it."""
        sha = hashlib.sha256()
        for group, names in (("steps", STEP_FIELDS), ("episodes", EPISODE_FIELDS)):
            for name in names:
                array = self.file[group][name]
                sha.update(f"{group}/{name}:{array.dtype}:{array.shape}".encode())
                for start in range(0, len(array), chunk):
                    block = array[start : start + chunk]
                    if block.dtype == object:  # variable-length strings: their bytes, not their pointers
                        sha.update(b"\0".join(v if isinstance(v, bytes) else str(v).encode() for v in block))
                    else:
                        sha.update(np.ascontiguousarray(block).tobytes())
        return sha.hexdigest()[:16]

    def close(self) -> None:
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _str(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
