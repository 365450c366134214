"""Backends: this process, local processes and a local Ray instance (2 CPUs) give the same results,
cell by cell and array by array; a failed task is reported with its index; checkpoints and data
travel by value (no shared filesystem assumed)."""

import os

import numpy as np
import pytest
import torch

from biro_model.data.io import DatasetReader
from biro_model.data.recorder import RecordConfig, record_demos
from biro_model.data.synthetic import synthetic_dataset
from biro_model.errors import ConfigError
from biro_model.parallel import Backend, run_tasks
from diffusion.config import DiffusionConfig, TrainConfig
from eval.controllers import ByValue, parse_controller
from eval.evaluate import EvalConfig, evaluate
from eval.seed_study import parse_seeds, train_seeds

ray = pytest.importorskip("ray")
RAY = Backend(workers=2, ray="local")
TINY = DiffusionConfig(latent_hidden=16, latent_dim=8, denoiser_hidden=32, denoiser_layers=2, time_embedding=16)


@pytest.fixture(scope="module", autouse=True)
def ray_instance():
    import sys

    # This module's functions travel to Ray's workers by value (they cannot import a test file).
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    if ray.is_initialized():
        ray.shutdown()


def _square(x):
    return x * x


def _fail_on_three(x):
    if x == 3:
        raise ValueError("three")
    return x


def _bad_input(x):
    raise ConfigError(f"task input {x} is wrong")


def _die_on_two(x):
    if x == 2:
        os._exit(3)  # a worker that dies, as in a crash of an extension module
    return x


def test_a_local_worker_that_dies_ends_the_job_with_an_error_not_a_wait():
    for method in ("spawn", "fork"):
        backend = Backend(workers=2, start_method=method)
        with pytest.raises(RuntimeError, match=r"worker process died .* before task \d of 4 finished"):
            list(run_tasks(_die_on_two, list(range(4)), backend, ordered=True))
    with pytest.raises(ValueError, match="three"):  # a task's own error is raised as it is
        list(run_tasks(_fail_on_three, list(range(5)), Backend(workers=2)))


def test_every_backend_runs_every_task_once():
    for backend in (Backend(), Backend(workers=2), RAY):
        for ordered in (False, True):
            results = list(run_tasks(_square, list(range(6)), backend, ordered=ordered))
            assert sorted(results) == [(k, k * k) for k in range(6)]
            if ordered:
                assert [k for k, _ in results] == list(range(6))


def test_a_failed_ray_task_names_itself_and_a_user_error_stays_one():
    with pytest.raises(RuntimeError, match=r"task 3 failed on Ray: ValueError: three"):
        list(run_tasks(_fail_on_three, list(range(5)), RAY))
    with pytest.raises(ConfigError, match="task input 0 is wrong"):
        list(run_tasks(_bad_input, [0], RAY))


def test_evaluation_on_ray_equals_local_processes_cell_by_cell():
    controllers = dict([parse_controller("rl", 0), parse_controller("diffusion", 0)])
    config = EvalConfig(terrains=("flat", "rough"), speeds=(0.3,), episodes=2, duration=1.5)
    local = evaluate(controllers, config, progress=False, backend=Backend(workers=2))
    on_ray = evaluate(controllers, config, progress=False, backend=RAY)
    assert local["cells"] == on_ray["cells"] and local["episodes"] == on_ray["episodes"]
    assert len(local["cells"]) == 4


def test_a_checkpoint_travels_by_value(tmp_path):
    from diffusion.policy import DiffusionController
    from eval.controllers import DEFAULTS

    copy = tmp_path / "policy.pt"
    copy.write_bytes(DEFAULTS["diffusion"].read_bytes())
    factory = ByValue(parse_controller(f"diffusion:{copy}", 0)[1])
    copy.unlink()  # the worker's machine has no such file
    controller = factory()
    assert isinstance(controller, DiffusionController)
    assert "birodiff-by-value" in controller.name  # built from this machine's one copy of the bytes
    again = ByValue(parse_controller("diffusion", 0)[1])()
    assert again.name == controller.name  # the same content: the same copy, nothing added
    obs = np.zeros((1, 150))
    reference = parse_controller("diffusion", 0)[1]()
    np.testing.assert_array_equal(controller.act(obs), reference.act(obs))


def test_mpc_demos_on_ray_record_the_same_arrays(tmp_path):
    from functools import partial

    from mpc_teacher.config import MPCConfig
    from mpc_teacher.controller import demo_source, make_mpc

    config = RecordConfig(terrains=("flat",), speeds=(0.3, 1.0), steps_per_cell=60, episode_s=1.2, seed=4)
    make = partial(make_mpc, config=MPCConfig())
    digests = []
    for name, backend in (("local", Backend(workers=2, start_method="fork")), ("ray", RAY)):
        record_demos(make, config, tmp_path / f"{name}.h5", demo_source(MPCConfig()), progress=False, backend=backend)
        with DatasetReader(tmp_path / f"{name}.h5") as reader:
            digests.append(reader.arrays_digest())
    assert digests[0] == digests[1]


def test_seed_trainings_on_ray_equal_local_processes(tmp_path):
    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=2, batch_size=500, lr_warmup_steps=2, save_every=2)
    local = train_seeds(
        data, tmp_path / "local", (0, 1), cfg, model_cfg=TINY, backend=Backend(workers=2), progress=False
    )
    on_ray = train_seeds(data, tmp_path / "ray", (0, 1), cfg, model_cfg=TINY, backend=RAY, progress=False)
    for seed in (0, 1):
        assert local[seed]["best_val_mse"] == on_ray[seed]["best_val_mse"]
        a = torch.load(tmp_path / "local" / f"seed_{seed}" / "best.pt", weights_only=True)["model"]
        b = torch.load(tmp_path / "ray" / f"seed_{seed}" / "best.pt", weights_only=True)["model"]
        assert all(torch.equal(a[k], b[k]) for k in a)
    assert local[0]["best_val_mse"] != local[1]["best_val_mse"]  # the seeds differ
    # a done seed is kept: asking again trains nothing (the files stay as they were)
    stamp = (tmp_path / "ray" / "seed_0" / "best.pt").stat().st_mtime_ns
    train_seeds(data, tmp_path / "ray", (0, 1, 2), cfg, model_cfg=TINY, backend=RAY, progress=False)
    assert (tmp_path / "ray" / "seed_0" / "best.pt").stat().st_mtime_ns == stamp
    assert (tmp_path / "ray" / "seed_2" / "done.json").exists()
    with pytest.raises(ConfigError, match="distinct seeds"):
        parse_seeds("1,1")


def test_teacher_labelled_seed_trainings_on_ray_equal_local_processes_and_name_the_teacher(tmp_path):
    """noise_labels="teacher": the RL checkpoint travels to Ray's workers by value, and every seed's
    run records the original checkpoint, not the worker's copy; the labels change the weights."""
    from dataclasses import replace

    from diffusion import checkpoint
    from eval.controllers import DEFAULTS
    from eval.relabel import teacher_record

    data = synthetic_dataset(tmp_path / "d.h5", 3000, "rl", 0, episode_steps=300)
    cfg = TrainConfig(epochs=1, batch_size=500, lr_warmup_steps=2, save_every=1, obs_noise=1.0)
    teacher = DEFAULTS["rl"]
    runs = {}
    for name, labels, backend in (
        ("local", "teacher", Backend(workers=2)),
        ("ray", "teacher", RAY),
        ("clean", "clean", Backend(workers=2)),
    ):
        labelled = replace(cfg, noise_labels=labels)
        train_seeds(
            data, tmp_path / name, (0, 1), labelled, model_cfg=TINY, backend=backend, progress=False, teacher=teacher
        )
        runs[name] = [checkpoint.load(tmp_path / name / f"seed_{s}" / "best.pt", use_ema=False) for s in (0, 1)]
    for seed in (0, 1):
        (_, a, _, a_info, _), (_, b, _, b_info, _), (_, clean, _, clean_info, _) = (
            runs[name][seed] for name in ("local", "ray", "clean")
        )
        a, b, clean = (torch.cat([p.detach().flatten() for p in m.parameters()]) for m in (a, b, clean))
        assert torch.equal(a, b) and not torch.allclose(a, clean)
        assert a_info["noise_teacher"] == b_info["noise_teacher"] == teacher_record(teacher)
        assert clean_info["noise_teacher"] is None


def test_rl_demos_on_ray_record_the_same_arrays_with_the_checkpoint_by_value(tmp_path):
    from functools import partial

    from eval.cli.data import rl_teacher_for
    from eval.controllers import DEFAULTS, by_value

    copy = tmp_path / "teacher.pt"
    copy.write_bytes(DEFAULTS["rl"].read_bytes())
    config = RecordConfig(terrains=("flat", "rough"), speeds=(0.3,), steps_per_cell=200, episode_s=2.0, num_envs=4)
    make = partial(rl_teacher_for, str(copy))
    source = {"kind": "rl"}
    record_demos(make, config, tmp_path / "here.h5", source, progress=False)
    shipped = by_value(make)
    copy.unlink()  # Ray's workers build the teacher from the bytes they were sent
    record_demos(shipped, config, tmp_path / "ray.h5", source, progress=False, backend=RAY)
    with DatasetReader(tmp_path / "here.h5") as a, DatasetReader(tmp_path / "ray.h5") as b:
        assert a.arrays_digest() == b.arrays_digest()
