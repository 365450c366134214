"""Offscreen rendering on the CPU (EGL, else OSMesa) and MP4/GIF writing of any rollout."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from biro_model.atomic import atomic_path
from biro_model.scene import Scene


class Renderer:
    """A camera that follows the base from the side and slightly ahead."""

    def __init__(self, scene: Scene, width: int = 640, height: int = 360, distance: float = 1.6):
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, 120.0, -18.0
        self.options = mujoco.MjvOption()
        self.options.geomgroup[3] = 0  # hide the collision primitives

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        """RGB image (height, width, 3) of the robot at ``qpos``."""
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.camera.lookat[:] = qpos[0:3] + np.array([0.0, 0.0, -0.1])
        self.renderer.update_scene(self.data, self.camera, self.options)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def write_video(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """MP4 or GIF by the file's suffix, written to a temp file and renamed (atomic)."""
    path = Path(path)
    if path.suffix not in (".gif", ".mp4"):
        raise ValueError(f"video {path}: expected a .mp4 or .gif suffix, found {path.suffix!r}")
    with atomic_path(path) as tmp:
        _write_frames(frames, tmp, fps)
    return path


def _write_frames(frames: list[np.ndarray], tmp: Path, fps: float) -> None:
    import imageio.v2 as imageio

    if tmp.suffix == ".gif":
        # GIFs are for pages (a README): half resolution by 2 x 2 averaging, about 4x smaller files.
        small = [f[: f.shape[0] // 2 * 2, : f.shape[1] // 2 * 2] for f in frames]
        small = [f.reshape(f.shape[0] // 2, 2, f.shape[1] // 2, 2, -1).mean(axis=(1, 3)) for f in small]
        small = [f.astype(np.uint8) for f in small]
        imageio.mimsave(tmp, small, duration=1000.0 / fps, loop=0)  # type: ignore[arg-type]  # imageio stubs
    elif tmp.suffix == ".mp4":
        imageio.mimsave(tmp, frames, fps=fps, codec="libx264", quality=7, macro_block_size=8)  # type: ignore[arg-type]


def write_image(image: np.ndarray, path: str | Path) -> Path:
    import imageio.v2 as imageio

    path = Path(path)
    with atomic_path(path) as tmp:
        imageio.imwrite(tmp, image)
    return path


def render_terrain(scene: Scene, path: str | Path, width: int = 1280, height: int = 720) -> Path:
    """A picture of the terrain ahead with the robot standing at the spawn pose."""
    renderer = Renderer(scene, width, height, distance=3.0)
    renderer.camera.azimuth, renderer.camera.elevation = 135.0, -25.0
    image = renderer.frame(scene.default_qpos)
    renderer.close()
    return write_image(image, path)
