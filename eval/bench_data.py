"""``birodiff bench data``: merge and load throughput on a generated dataset pair, peak memory, and
what the data's trust costs.

The pair is synthetic but valid (finite, in-range targets, unit gravity, regular time), 250,000
steps each (500,000 together), written through the project's writer. The merge runs with every
check on; its report times each stage. The cost of trust, as shares of the merge's time:
- validation: the episode-table and value checks (measured in the merge);
- checksums: the output's read-back check before the rename (measured in the merge), plus the
  fletcher32 filter's own cost on the merge's one write and two reads (the inputs, then the output
  check), from the same arrays written and read with and without the filter here (best of 3).
"""

from __future__ import annotations

import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import h5py

from biro_model.data.io import CHUNK, STEP_FIELDS
from biro_model.data.loader import DemoLoader
from biro_model.data.merge import merge_datasets
from biro_model.data.synthetic import synthetic_dataset


def bench_data(steps: int = 500_000, seed: int = 0, folder: str | None = None) -> dict:
    with tempfile.TemporaryDirectory(dir=folder) as name:
        tmp = Path(name)
        a = synthetic_dataset(tmp / "a.h5", steps // 2, "rl", seed)
        b = synthetic_dataset(tmp / "b.h5", steps - steps // 2, "mpc", seed + 1)
        disk = a.stat().st_size + b.stat().st_size
        start = time.perf_counter()
        report = merge_datasets([a, b], tmp / "merged.h5")
        merge_s = time.perf_counter() - start
        merged_disk = (tmp / "merged.h5").stat().st_size
        filter_s = _fletcher32_seconds(tmp / "merged.h5", tmp)

        tracemalloc.start()
        start = time.perf_counter()
        loader = DemoLoader(tmp / "merged.h5", split="all")
        samples = 0
        for obs, _ in loader.batches(4000, shuffle=True, seed=seed):
            samples += len(obs)
        load_s = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        loader.close()
    timings = report.timings
    checksum_s = timings["check"] + filter_s["write"] + 2 * filter_s["read"]
    return {
        "steps": report.steps,
        "merge_s": merge_s,
        "merge_stages_s": timings,
        "validation_share_of_merge": timings["validate"] / merge_s,
        "checksum_share_of_merge": checksum_s / merge_s,
        "fletcher32_filter_s": filter_s,
        "merge_steps_per_s": report.steps / merge_s,
        "load_steps_per_s": samples / load_s,
        "dataset_bytes_on_disk": merged_disk,
        "inputs_bytes_on_disk": disk,
        "load_peak_bytes": peak,
        "load_peak_over_disk": peak / merged_disk,
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "target_merge_s": 10.0,
        "target_peak_over_disk": 2.0,
        "target_met": bool(merge_s <= 10.0 and peak / merged_disk <= 2.0),
    }


def _fletcher32_seconds(path: Path, folder: Path, repeats: int = 3) -> dict[str, float]:
    """Extra seconds the fletcher32 filter adds to one write and one read of ``path``'s step arrays
    (the same chunks and compression as the writer's, best of ``repeats`` each way)."""
    with h5py.File(path, "r") as f:
        arrays = {name: f["steps"][name][:] for name in STEP_FIELDS}
    best: dict[tuple[str, bool], float] = {}
    for _ in range(repeats):
        for checksum in (True, False):
            copy = folder / f"copy_{int(checksum)}.h5"
            start = time.perf_counter()
            with h5py.File(copy, "w") as f:
                for name, array in arrays.items():
                    chunks = (CHUNK, *array.shape[1:])
                    f.create_dataset(name, data=array, chunks=chunks, compression="lzf", fletcher32=checksum)
            write = time.perf_counter() - start
            start = time.perf_counter()
            with h5py.File(copy, "r") as f:
                for name in arrays:
                    f[name][:]
            read = time.perf_counter() - start
            for key, value in ((("write", checksum), write), (("read", checksum), read)):
                best[key] = min(best.get(key, float("inf")), value)
            copy.unlink()
    return {op: max(best[(op, True)] - best[(op, False)], 0.0) for op in ("write", "read")}
