"""``birodiff export``: a controller of the registry as an ONNX file (diffusion, BC, RL teacher).

The spec is the one ``eval --controller`` takes, so an export names the same checkpoint and sampler
options: ``diffusion[:CKPT][?sampler=ddim&steps=10&eta=1&deterministic=1&zero_noise=1&execute=K]``, ``bc[:CKPT]``,
``rl[:CKPT]``. The MPC teacher is an optimisation per step, not a network: it has no export.
"""

from __future__ import annotations

from pathlib import Path

from biro_model.errors import ConfigError
from eval.controllers import resolve

EXPORTABLE = {"diffusion": "diffusion", "bc": "bc", "rl": "rl"}  # checkpoint kind -> exporter


def export_policy(spec: str, out: str | Path) -> dict:
    """Export the controller ``spec`` to ``out`` (written atomically); returns the file's metadata."""
    name, kind, path, options = resolve(spec)
    if kind.checkpoint_kind not in EXPORTABLE or path is None:
        raise ConfigError(f"export: {name!r} has no network to export (exportable: diffusion kinds, bc, rl)")
    if kind.checkpoint_kind == "rl":
        from rl_teacher.export import export_checkpoint as export_rl

        return export_rl(path, out)
    from diffusion.export import export_checkpoint

    return export_checkpoint(
        path,
        out,
        sampler=options.get("sampler", "ddpm"),
        steps=int(options.get("steps", 10)),
        deterministic=options.get("deterministic", "0") in ("1", "true"),
        execute=int(options["execute"]) if "execute" in options else None,
        eta=float(options.get("eta", 0.0)),
        zero_noise=options.get("zero_noise", "0") in ("1", "true"),
    )
