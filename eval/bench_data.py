"""``birodiff bench data``: merge and load throughput on a generated dataset pair, and peak memory.

The pair is synthetic but valid (finite, in-range targets, unit gravity, regular time), 250,000
steps each (500,000 together), written through the project's writer.
"""

from __future__ import annotations

import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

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
    return {
        "steps": report.steps,
        "merge_s": merge_s,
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
