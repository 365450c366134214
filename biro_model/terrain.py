"""Terrain geometry: each kind adds static geoms to an MjSpec and gives its exact height map.

Every terrain has a flat pad (height 0) for x < spec.start, where the robot spawns at the
origin, and runs ``length`` m along +x. Geometry:
- flat: an infinite plane.
- slope: a pad box and a ramp box tilted by ``deg`` (a box, not a heightfield, so the ramp is
  an exact plane of any length).
- rough, rough_slope: one heightfield (smooth features, 5 cm cells).
- steps: one box per stair (exact vertical risers).
- discrete: one box per block (exact vertical risers). A heightfield cannot make a riser (each
  cell is two triangles, so an edge is a one-cell ramp), and MuJoCo's hfield contact loses Bolt's
  1.6 cm foot sphere on such steep cells: measured with 2 cm cells, stance feet sank into the
  blocks by 3.3 cm (p99; max 3.5 cm; 0.7-0.8 cm on flat ground and rough terrain), the foot then
  caught inside the terrain. legged_gym's discrete obstacles have vertical sides too (its trimesh conversion makes
  steep cells vertical).
``Terrain.height_at(x, y)`` returns the surface height the physics sees (the hfield's own
triangulation), so controllers, rewards and the env's info all use one height map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from biro_model.mujoco_model import TERRAIN_CONAFFINITY, TERRAIN_CONTYPE, TERRAIN_GROUP
from biro_model.robot_config import ContactConfig
from biro_model.terrain_spec import TerrainSpec

BACK = 3.0  # m of terrain behind the robot (x < 0)
ROUGH_CELL = 0.05  # m, hfield cell of rough terrains (features are 0.2 m)


@dataclass
class HeightGrid:
    """A heightfield: heights (nrow along y, ncol along x) on a regular grid starting at (x0, y0)."""

    heights: np.ndarray  # (nrow, ncol), m
    x0: float
    y0: float
    cell: float

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # MuJoCo splits cell (r, c) along the diagonal from (r, c) to (r+1, c+1) into two triangles.
        nrow, ncol = self.heights.shape
        u = np.clip((np.asarray(x) - self.x0) / self.cell, 0, ncol - 1 - 1e-9)
        v = np.clip((np.asarray(y) - self.y0) / self.cell, 0, nrow - 1 - 1e-9)
        c, r = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - c, v - r
        h = self.heights
        h00, h01, h10, h11 = h[r, c], h[r, c + 1], h[r + 1, c], h[r + 1, c + 1]
        lower = fu >= fv  # triangle (r,c), (r,c+1), (r+1,c+1)
        return np.where(
            lower,
            h00 + fu * (h01 - h00) + fv * (h11 - h01),
            h00 + fv * (h10 - h00) + fu * (h11 - h10),
        )


@dataclass
class Blocks:
    """Discrete terrain: block (i, j) spans x_edges[j]..x_edges[j+1] (the last one to x_stop) and
    y_edges[i]..y_edges[i+1] (the last one to y_stop); its top is heights[i, j]. Flat (0) before
    x_edges[0]."""

    x_edges: np.ndarray  # (nx,)
    y_edges: np.ndarray  # (ny,)
    heights: np.ndarray  # (ny, nx), m
    x_stop: float
    y_stop: float

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ix = np.searchsorted(self.x_edges, x, side="right") - 1
        iy = np.clip(np.searchsorted(self.y_edges, y, side="right") - 1, 0, len(self.y_edges) - 1)
        return np.where(ix >= 0, self.heights[iy, np.clip(ix, 0, None)], 0.0)


@dataclass
class Terrain:
    spec: TerrainSpec
    grid: HeightGrid | None = None  # heightfield terrains
    step_edges: np.ndarray | None = None  # steps: x where each stair starts, (n,)
    step_heights: np.ndarray | None = None  # steps: height of each stair's tread, (n,)
    blocks: Blocks | None = None  # discrete

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height (m) under world points (x, y); any broadcastable shapes."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        s = self.spec
        if s.kind == "flat":
            return np.zeros_like(x)
        if s.kind == "slope":
            run = np.clip(x - s.start, 0.0, s.length * math.cos(math.radians(s.deg)))
            return s.sign * math.tan(math.radians(s.deg)) * run
        if s.kind == "steps":
            assert self.step_edges is not None and self.step_heights is not None  # built with the steps
            k = np.searchsorted(self.step_edges, x, side="right") - 1
            return np.where(k >= 0, self.step_heights[np.clip(k, 0, None)], 0.0)
        if s.kind == "discrete":
            assert self.blocks is not None  # built with the discrete terrain
            return self.blocks.height_at(x, y)
        assert self.grid is not None  # every other kind has a height grid
        return self.grid.height_at(x, y)


def build_terrain(spec: TerrainSpec, world: mujoco.MjsBody, mj_spec: mujoco.MjSpec, contact: ContactConfig) -> Terrain:
    """Add the terrain's geoms to ``world`` (and its hfield asset to ``mj_spec``)."""
    geom_defaults = dict(
        contype=TERRAIN_CONTYPE,
        conaffinity=TERRAIN_CONAFFINITY,
        condim=3,
        priority=1,  # the terrain's friction and condim win in every contact
        friction=[contact.friction, 0.005, 0.0001],
        solref=[contact.solref_timeconst, contact.solref_dampratio],
        solimp=list(contact.solimp),
        group=TERRAIN_GROUP,
        material="terrain",
    )
    if spec.kind == "flat":
        world.add_geom(name="terrain_plane", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], **geom_defaults)
        return Terrain(spec)
    if spec.kind == "slope":
        _add_box(world, "terrain_pad", -BACK, spec.start, spec.width, 0.0, geom_defaults)
        angle = math.radians(spec.deg) * spec.sign
        half = np.array([spec.length / 2, spec.width / 2, 0.5])
        # Rotation about -y by `angle` raises the +x end; the box's top face passes (start, 0, 0).
        quat = np.array([math.cos(angle / 2), 0.0, -math.sin(angle / 2), 0.0])
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        center = np.array([spec.start, 0.0, 0.0]) + rot.reshape(3, 3) @ np.array([half[0], 0.0, -half[2]])
        world.add_geom(
            name="terrain_ramp", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=center, quat=quat, **geom_defaults
        )
        return Terrain(spec)
    if spec.kind == "steps":
        n = int(spec.length // spec.tread)
        edges = spec.start + spec.tread * np.arange(n)
        heights = spec.sign * spec.rise * (np.arange(n) + 1)
        bottom = min(0.0, heights.min()) - 0.5
        _add_box(world, "terrain_pad", -BACK, spec.start, spec.width, 0.0, geom_defaults, bottom)
        for i in range(n):
            _add_box(
                world,
                f"terrain_step{i}",
                edges[i],
                edges[i] + spec.tread,
                spec.width,
                heights[i],
                geom_defaults,
                bottom,
            )
        return Terrain(spec, step_edges=edges, step_heights=heights)
    if spec.kind == "discrete":
        blocks = _blocks(spec)
        bottom = min(0.0, float(blocks.heights.min())) - 0.5
        _add_box(world, "terrain_pad", -BACK, spec.start, spec.width, 0.0, geom_defaults, bottom)
        x_ends = np.append(blocks.x_edges[1:], blocks.x_stop)
        y_ends = np.append(blocks.y_edges[1:], blocks.y_stop)
        for i, (y0, y1) in enumerate(zip(blocks.y_edges, y_ends, strict=True)):
            for j, (x0, x1) in enumerate(zip(blocks.x_edges, x_ends, strict=True)):
                top = blocks.heights[i, j]
                world.add_geom(
                    name=f"terrain_block{i}_{j}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[(x1 - x0) / 2, (y1 - y0) / 2, (top - bottom) / 2],
                    pos=[(x0 + x1) / 2, (y0 + y1) / 2, (top + bottom) / 2],
                    **geom_defaults,
                )
        return Terrain(spec, blocks=blocks)
    grid = _height_grid(spec)
    _add_hfield(world, mj_spec, grid, geom_defaults)
    return Terrain(spec, grid=grid)


def _add_box(world, name, x_from, x_to, width, top, defaults, bottom=None) -> None:
    bottom = top - 0.5 if bottom is None else bottom
    world.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[(x_to - x_from) / 2, width / 2, (top - bottom) / 2],
        pos=[(x_to + x_from) / 2, 0.0, (top + bottom) / 2],
        **defaults,
    )


def _blocks(spec: TerrainSpec) -> Blocks:
    """Blocks of random widths in [block_min, block_max] along x and y, tops uniform in
    [-height, height], from x = start to length and across the width."""
    rng = np.random.default_rng(spec.seed)
    half = spec.width / 2
    x_edges = _random_edges(rng, spec.start, spec.length, spec.block_min, spec.block_max)
    y_edges = _random_edges(rng, -half, half, spec.block_min, spec.block_max)
    heights = rng.uniform(-spec.height, spec.height, size=(len(y_edges), len(x_edges)))
    return Blocks(x_edges, y_edges, heights, spec.length, half)


def _height_grid(spec: TerrainSpec) -> HeightGrid:
    rng = np.random.default_rng(spec.seed)
    cell = ROUGH_CELL
    xs = np.arange(-BACK, spec.length + cell / 2, cell)
    ys = np.arange(-spec.width / 2, spec.width / 2 + cell / 2, cell)
    on_feature = xs >= spec.start  # the pad stays flat
    # rough, rough_slope: uniform noise on a `feature`-spaced grid, bilinearly interpolated.
    coarse_x = np.arange(spec.start, xs[-1] + spec.feature, spec.feature)
    coarse_y = np.arange(ys[0], ys[-1] + spec.feature, spec.feature)
    coarse = rng.uniform(-spec.amp, spec.amp, size=(len(coarse_y), len(coarse_x)))
    coarse[:, 0] = 0.0  # the noise starts from the pad's height
    noise = _bilinear(coarse, coarse_x, coarse_y, xs, ys) * on_feature[None, :]
    ramp = spec.sign * math.tan(math.radians(spec.deg)) * np.clip(xs - spec.start, 0.0, None)
    return HeightGrid(noise + ramp[None, :], xs[0], ys[0], cell)


def _random_edges(rng: np.random.Generator, start: float, stop: float, low: float, high: float) -> np.ndarray:
    edges = [start]
    while edges[-1] < stop:
        edges.append(edges[-1] + rng.uniform(low, high))
    return np.array(edges[:-1])


def _bilinear(values: np.ndarray, gx: np.ndarray, gy: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """values (len(gy), len(gx)) on grid (gx, gy) -> (len(y), len(x)), clamped outside."""
    along_x = np.stack([np.interp(x, gx, row) for row in values])  # (len(gy), len(x))
    return np.stack([np.interp(y, gy, col) for col in along_x.T], axis=1)  # (len(y), len(x))


def _add_hfield(world, mj_spec: mujoco.MjSpec, grid: HeightGrid, defaults) -> None:
    nrow, ncol = grid.heights.shape
    low, high = float(grid.heights.min()), float(grid.heights.max())
    span = max(high - low, 1e-6)
    half_x, half_y = (ncol - 1) * grid.cell / 2, (nrow - 1) * grid.cell / 2
    # MuJoCo's hfield: elevation = data * size[2] above the geom, data in [0, 1]; size[3] = base depth.
    mj_spec.add_hfield(
        name="terrain_hfield",
        nrow=nrow,
        ncol=ncol,
        size=[half_x, half_y, span, 0.5],
        userdata=((grid.heights - low) / span).astype(np.float32).ravel().tolist(),
    )
    world.add_geom(
        name="terrain_hfield",
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain_hfield",
        pos=[grid.x0 + half_x, grid.y0 + half_y, low],
        **defaults,
    )
