import pytest

from biro_model.errors import ConfigError
from biro_model.pinocchio_model import build_pinocchio
from biro_model.robot_config import RobotConfig
from biro_model.scene import build_scene


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"joint_names": ("a", "b")}, "joint_names"),
        ({"kp": (4.0,) * 5}, "kp"),
        ({"torque_limit": (0.0,) * 6}, "torque_limit"),
        ({"default_joint_pos": (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)}, "default_joint_pos"),
        ({"joint_lower": (1.0,) * 6}, "joint_lower"),
        ({"urdf": "/nonexistent/robot.urdf"}, "urdf"),
    ],
)
def test_bad_robot_config_names_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        RobotConfig(**overrides).urdf_path  # noqa: B018 (path resolution is part of validation)


def test_joint_missing_from_urdf_is_named():
    names = ("FL_HAA", "FL_HFE", "FL_KNEE", "FR_HAA", "FR_HFE", "FR_KFE")
    with pytest.raises(ConfigError, match="FL_KNEE"):
        build_pinocchio(RobotConfig(joint_names=names))
    with pytest.raises(ConfigError, match="FL_KNEE"):
        build_scene(RobotConfig(joint_names=names))


def test_identity_hash_changes_with_the_config():
    assert RobotConfig().identity_hash() == RobotConfig().identity_hash()
    assert RobotConfig().identity_hash() != RobotConfig(kp=(5.0,) * 6).identity_hash()
