"""The wheel, installed as a user would: outside the checkout, in a fresh virtual environment."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_readme import python_blocks

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def run(*args, cwd=None, env=None) -> str:
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{args}: {result.stdout[-2000:]}\n{result.stderr[-2000:]}"
    return result.stdout


def test_the_wheel_works_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(ROOT))
    (wheel,) = wheels.glob("birodiff-*.whl")
    venv = tmp_path / "venv"
    run(sys.executable, "-m", "venv", str(venv))
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q"]
    run(*pip, "torch==2.13.0")  # the CPU wheel (never a CUDA build)
    run(*pip, "-c", str(ROOT / "constraints.txt"), str(wheel))
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BIRODIFF_CHECKPOINTS")}
    birodiff = str(venv / "bin" / "birodiff")
    assert run(birodiff, "--version", cwd=work, env=env).startswith("birodiff 0.1.0 (code ")
    out = work / "eval"
    run(birodiff, "eval", "--controller", "diffusion", "--terrains", "flat", "--speeds", "0.3", "--episodes", "1",
        "--duration", "3", "--out", str(out), cwd=work, env=env)  # fmt: skip
    assert (out / "results.json").exists()
    site = run(str(venv / "bin" / "python"), "-c", "import eval, biro_model; print(eval.__file__)", cwd=work, env=env)
    assert str(ROOT) not in site  # the installed copy, not the checkout
    top = {p.name for p in next((venv / "lib").glob("python3*")).joinpath("site-packages").iterdir()}
    assert "tests" not in top and {"biro_model", "eval", "diffusion", "rl_teacher", "mpc_teacher"} <= top
    for block in python_blocks():
        run(str(venv / "bin" / "python"), "-c", block, cwd=work, env=env)
