"""Exported policies as ONNX files: one writer and one reader for every exported kind.

An exported file is one graph from contract observations to joint targets,

    inputs   observation (N, 150) float32     the contract's observation, as the env gives it
             noise (S + 1, N, 6H) float32     diffusion policies only: x_T first, then one draw per step
    output   joint_targets (N, H, 6) float32  rad, absolute, URDF joint order (H = 1: one action)

with the contract it was made under in the ONNX metadata (``metadata_props``, every value JSON):
the robot's fields under ``robot.*`` (joint names in order, default pose, PD gains, joint ranges),
``control_hz``, ``state_layout``, ``history``, ... as in a demo dataset's metadata, and the policy's
own fields under ``policy.*`` (kind, sampler, steps, horizon, execute, the checkpoint's digest).
A reader rebuilds the nested dict; a robot-side program reads the same keys with any ONNX library.
"""

from __future__ import annotations

import hashlib
import io
import json
import warnings
from pathlib import Path

from biro_model.atomic import atomic_path
from biro_model.contract import ControlRate
from biro_model.data.schema import MUST_MATCH, contract_metadata, get_field, same_value
from biro_model.errors import ConfigError
from biro_model.provenance import code_revision, package_version
from biro_model.robot_config import RobotConfig

FORMAT_VERSION = 1
OPSET = 18  # rsl_rl's exporter's opset
INPUT_OBSERVATION, INPUT_NOISE, OUTPUT = "observation", "noise", "joint_targets"


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex): which checkpoint an export came from."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _flatten(meta: dict, prefix: str = "") -> dict[str, str]:
    """{"robot": {"kp": [...]}} -> {"robot.kp": "[...]"}: one metadata entry per leaf, JSON values."""
    out: dict[str, str] = {}
    for key, value in meta.items():
        if isinstance(value, dict) and key in ("robot", "policy"):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = json.dumps(value)
    return out


def _nest(props: dict[str, str]) -> dict:
    out: dict = {}
    for key, text in props.items():
        head, _, leaf = key.rpartition(".")
        node = out
        for part in head.split(".") if head else ():
            node = node.setdefault(part, {})
        try:
            node[leaf] = json.loads(text)
        except json.JSONDecodeError:
            node[leaf] = text  # metadata another tool added
    return out


def export_module(
    module,
    example_inputs: tuple,
    out: str | Path,
    policy: dict,
    robot: RobotConfig | None = None,
    rate: ControlRate | None = None,
) -> dict:
    """Trace ``module`` (inputs ``observation`` [and ``noise``], output ``joint_targets``, the robot
    count N dynamic) to ONNX, add the contract and ``policy`` to its metadata, check it, and write it
    atomically to ``out``. Returns the metadata written (nested)."""
    import onnx
    import torch

    names = [INPUT_OBSERVATION, INPUT_NOISE][: len(example_inputs)]
    dynamic = {INPUT_OBSERVATION: {0: "robots"}, INPUT_NOISE: {1: "robots"}, OUTPUT: {0: "robots"}}
    buffer = io.BytesIO()
    # The TorchScript exporter: it traces the unrolled sampling loop in seconds (the dynamo exporter
    # took ~1 min here, and its graph ran ~3x slower under onnxruntime).
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's notes on constants it folds (the loop's steps)
        torch.onnx.export(
            module.eval(),
            example_inputs,
            buffer,  # type: ignore[arg-type]  # a file object is accepted
            dynamo=False,
            opset_version=OPSET,
            input_names=names,
            output_names=[OUTPUT],
            dynamic_axes={k: v for k, v in dynamic.items() if k in (*names, OUTPUT)},
        )
    model = onnx.load_from_string(buffer.getvalue())
    meta = {
        "format": "birodiff-policy",
        "format_version": FORMAT_VERSION,
        **contract_metadata(robot or RobotConfig(), rate or ControlRate()),
        "policy": {**policy, "birodiff_version": package_version(), "code_revision": code_revision()},
    }
    for key, value in _flatten(meta).items():
        model.metadata_props.add(key=key, value=value)
    model.producer_name = "birodiff"
    onnx.checker.check_model(model)
    with atomic_path(out) as tmp:
        onnx.save(model, str(tmp))
    return meta


def read_metadata(path: str | Path) -> dict:
    """The nested metadata of an exported policy; a clear error for a missing file, a file that is
    not ONNX, or an ONNX file this project did not export."""
    import onnx

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such ONNX file")
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as error:  # protobuf's DecodeError and friends
        raise ConfigError(f"{path}: not an ONNX file ({type(error).__name__})") from None
    meta = _nest({p.key: p.value for p in model.metadata_props})
    if meta.get("format") != "birodiff-policy":
        raise ConfigError(f"{path}: an ONNX file without this project's metadata (no format 'birodiff-policy')")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{path}: export format {meta.get('format_version')}, this code reads {FORMAT_VERSION}")
    return meta


def check_contract(path: str | Path, meta: dict, robot: RobotConfig | None = None, rate: ControlRate | None = None):
    """Refuse an exported policy made for another robot, joint order, rate or observation layout:
    the same fields a dataset merge requires to match, named with expected and found values."""
    here = contract_metadata(robot or RobotConfig(), rate or ControlRate())
    for field in MUST_MATCH:
        try:
            found = get_field(meta, field)
        except KeyError:
            raise ConfigError(f"{path}: metadata has no {field}") from None
        expected = get_field(here, field)
        if not same_value(found, expected):
            raise ConfigError(f"{path}: {field} is {found}, this robot's is {expected}")
