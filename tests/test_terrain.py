import math

import mujoco
import numpy as np
import pytest

from biro_model.errors import ConfigError
from biro_model.scene import build_scene
from biro_model.terrain_spec import parse_terrain

ALL = ["flat", "slope", "slope:dir=down,deg=5.7", "rough", "rough_slope", "steps", "steps:dir=down", "discrete"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("hills", "kind"),
        ("slope:deg=abc", "'deg'"),
        ("slope:rise=0.1", "'rise'"),
        ("steps:dir=sideways", "'dir'"),
        ("rough:amp=-1", "'amp'"),
        ("slope:deg=50", "'deg'"),
        ("discrete:block_min=0.8,block_max=0.5", "block_min"),
        ("rough:amp", "KEY=VALUE"),
    ],
)
def test_bad_spec_names_the_problem(text, needle):
    with pytest.raises(ConfigError, match=needle):
        parse_terrain(text)


def test_spec_round_trip():
    for text in ["flat", "slope:deg=5.7,dir=down", "rough:amp=0.02", "discrete:height=0.05,seed=3"]:
        assert parse_terrain(parse_terrain(text).to_string()) == parse_terrain(text)


def _ray_heights(scene, x, y):
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # terrain geoms only
    out = []
    for xi, yi in zip(x, y, strict=True):
        geom = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(scene.model, data, np.array([xi, yi, 20.0]), np.array([0, 0, -1.0]), group, 1, -1, geom)
        out.append(20.0 - dist)
    return np.array(out)


@pytest.mark.parametrize("text", ALL)
def test_height_map_matches_the_physics(text):
    scene = build_scene(terrain=text)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-2.0, 70.0, 300), rng.uniform(-1.5, 1.5, 300)
    if scene.terrain.spec.kind == "steps":  # keep rays off the vertical risers
        frac = (x - scene.terrain.spec.start) % scene.terrain.spec.tread
        keep = (frac > 0.01) & (frac < scene.terrain.spec.tread - 0.01)
        x, y = x[keep], y[keep]
    if scene.terrain.spec.kind == "discrete":  # and off the blocks' risers
        blocks = scene.terrain.blocks
        gap_x = np.abs(x[:, None] - blocks.x_edges[None, :]).min(axis=1)
        gap_y = np.abs(y[:, None] - blocks.y_edges[None, :]).min(axis=1)
        keep = (gap_x > 0.01) & (gap_y > 0.01)
        x, y = x[keep], y[keep]
    assert len(x) > 200
    np.testing.assert_allclose(scene.terrain.height_at(x, y), _ray_heights(scene, x, y), atol=2e-6)
    assert np.all(scene.terrain.height_at(np.array([0.0, -1.0]), np.array([0.0, 0.5])) == 0.0)  # the spawn pad


def test_slope_angle_from_the_compiled_model():
    for deg, sign in [(10.2, 1.0), (5.7, -1.0)]:
        scene = build_scene(terrain=f"slope:deg={deg},dir={'up' if sign > 0 else 'down'}")
        model = scene.model
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[model.geom("terrain_ramp").id])
        normal = rot.reshape(3, 3)[:, 2]
        assert math.degrees(math.acos(normal[2])) == pytest.approx(deg, abs=1e-9)
        assert np.sign(-normal[0]) == sign  # uphill: the normal leans back toward -x
        length = 2 * model.geom_size[model.geom("terrain_ramp").id, 0]
        assert length * math.cos(math.radians(deg)) > 60 * 1.0 + 1  # 60 s at 1 m/s


def test_stair_rise_and_tread_from_the_compiled_model():
    scene = build_scene(terrain="steps:rise=0.04,tread=0.25")
    model = scene.model
    steps = sorted(
        (g for g in range(model.ngeom) if model.geom(g).name.startswith("terrain_step")),
        key=lambda g: model.geom_pos[g, 0],
    )
    tops = np.array([model.geom_pos[g, 2] + model.geom_size[g, 2] for g in steps])
    treads = np.array([2 * model.geom_size[g, 0] for g in steps])
    np.testing.assert_allclose(np.diff(tops), 0.04, atol=1e-12)
    np.testing.assert_allclose(treads, 0.25, atol=1e-12)
    assert tops[0] == pytest.approx(0.04)


def _hfield_heights(scene):
    model = scene.model
    nrow, ncol = model.hfield_nrow[0], model.hfield_ncol[0]
    data = model.hfield_data.reshape(nrow, ncol) * model.hfield_size[0, 2]
    return data + model.geom_pos[model.geom("terrain_hfield").id, 2]


def test_rough_amplitude_and_seed_from_the_compiled_model():
    scene = build_scene(terrain="rough:amp=0.02")
    heights = _hfield_heights(scene)
    start_col = round((scene.terrain.spec.start + 3.0) / 0.05) + 5
    feature = heights[:, start_col:]
    assert feature.max() <= 0.02 + 1e-6 and feature.min() >= -0.02 - 1e-6
    assert feature.max() - feature.min() > 1.8 * 0.02  # uniform noise fills its range
    assert feature.std() > 0.005
    same = _hfield_heights(build_scene(terrain="rough:amp=0.02"))
    other = _hfield_heights(build_scene(terrain="rough:amp=0.02,seed=1"))
    np.testing.assert_array_equal(heights, same)
    assert np.abs(heights - other).max() > 0.01


def test_rough_slope_combines_ramp_and_noise():
    scene = build_scene(terrain="rough_slope")
    x = np.linspace(10, 60, 500)
    h = scene.terrain.height_at(x, np.zeros_like(x))
    slope = np.polyfit(x, h, 1)[0]
    assert math.degrees(math.atan(slope)) == pytest.approx(10.2, abs=0.1)
    residual = h - np.polyval(np.polyfit(x, h, 1), x)
    assert 0.005 < np.abs(residual).max() <= 0.015 + 2e-3


def test_discrete_blocks_from_the_compiled_model():
    scene = build_scene(terrain="discrete")
    model = scene.model
    blocks = [g for g in range(model.ngeom) if model.geom(g).name.startswith("terrain_block")]
    tops = np.array([model.geom_pos[g, 2] + model.geom_size[g, 2] for g in blocks])
    assert tops.max() <= 0.03 + 1e-9 and tops.min() >= -0.03 - 1e-9
    assert (tops > 0.01).mean() > 0.2 and (tops < -0.01).mean() > 0.2  # raised and lowered
    sizes = np.array([2 * model.geom_size[g, :2] for g in blocks])  # the last row/column may be cut short
    assert np.median(sizes, axis=0).min() > 0.3 and sizes.max() <= 0.6 + 1e-9
    # Blocks tile the terrain: their footprints add up to the feature's area, no gaps or overlaps.
    spec = scene.terrain.spec
    assert sizes.prod(axis=1).sum() == pytest.approx((spec.length - spec.start) * spec.width, rel=1e-9)
    # A riser is vertical: just either side of a block edge, the heights are the two blocks' tops.
    b = scene.terrain.blocks
    x, y = b.x_edges[5], 0.5 * (b.y_edges[2] + b.y_edges[3])
    left, right = _ray_heights(scene, np.array([x - 1e-3, x + 1e-3]), np.array([y, y]))
    assert left == pytest.approx(b.heights[2, 4], abs=2e-6) and right == pytest.approx(b.heights[2, 5], abs=2e-6)


def test_contact_softer_than_the_physics_step_allows_is_refused():
    from biro_model.robot_config import ContactConfig, RobotConfig
    from biro_model.scene import build_scene

    with pytest.raises(ConfigError, match="solref_timeconst"):
        build_scene(RobotConfig(contact=ContactConfig(solref_timeconst=0.005)))
    with pytest.raises(ConfigError, match="solimp"):
        RobotConfig(contact=ContactConfig(solimp=(0.99, 0.9, 0.001, 0.5, 2.0)))


def test_every_key_value_text_reads_alike():
    """Terrain specs, perturbations and reward overrides share one KEY=VALUE reader: same syntax,
    the same three errors (no '=', an unknown key naming the keys, a value that does not read)."""
    from biro_model.errors import ConfigError
    from biro_model.perturbations import parse_perturbations
    from biro_model.terrain_spec import parse_terrain
    from rl_teacher.config import RewardScales, with_floats

    readers = {
        "terrain": lambda text: parse_terrain(f"slope:{text}"),
        "perturbation": parse_perturbations,
        "reward": lambda text: with_floats(RewardScales(), text, "--reward"),
    }
    good = {"terrain": "deg=3, seed=2", "perturbation": "push=0.5, delay=1", "reward": "feet_slip=-0.1, torques=0"}
    key = {"terrain": "deg", "perturbation": "push", "reward": "feet_slip"}
    for name, read in readers.items():
        read(good[name])  # spaces around items are fine
        with pytest.raises(ConfigError, match="expected KEY=VALUE"):
            read(key[name])
        with pytest.raises(ConfigError, match=r"unknown key 'nope' \(keys: .*" + key[name]):
            read("nope=1")
        with pytest.raises(ConfigError, match=rf"key '{key[name]}' expected .*found 'x'"):
            read(f"{key[name]}=x")
