"""The robot: one typed config from which both the Pinocchio and the MuJoCo models are built.

The default is ODRI Bolt from ``example-robot-data`` (a 6-DOF point-foot biped like the paper's
Stoch BiRo). Another 6-DOF point-foot biped needs only a new ``RobotConfig``.

Limits (the URDF's +-10 rad and 1000 N m are placeholders):
- Torque: Bolt's actuators have Kt = 0.025 N m/A, a 9:1 gear and a 12 A current limit
  (robot_properties_bolt config), so 0.025 * 9 * 12 = 2.7 N m at the joint.
- Joint ranges: Bolt's URDF and its config give none. We set mechanical ranges from the geometry:
  hip abduction (HAA) +-0.6 rad keeps the thigh clear of the body; hip flexion (HFE) -1.0..1.8 rad
  covers the walking range around the 0.785 rad standing pose with the shank clear of the body;
  the knee (KFE) bends backwards only, -2.6..0.0 rad (0 is the straight leg, no hyperextension).
- Gains: Kp 4.0 N m/rad, Kd 0.2 N m s/rad (Gepetto/BoltLocomotion and rafacelente/bolt RL work).
- Armature: the rotor inertia reflected through the gear, ~4.5e-6 kg m^2 * 9^2 = 3.6e-4 kg m^2
  (ODRI actuator module); without it the 0.03 kg shank under Kd 0.2 is needlessly stiff.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from biro_model.errors import ConfigError

# A URDF source is a file path or "example-robot-data:<robot>/<file>".
EXAMPLE_ROBOT_DATA = "example-robot-data:"


@dataclass(frozen=True)
class ContactConfig:
    """Foot contact. Only small foot spheres (and fall-detection primitives) collide.

    Stiffness: MuJoCo's default soft contact (solref 0.02 s, solimp 0.9/0.95) let Bolt's 1.6 cm
    foot sink up to 1.9 cm into the ground at touchdown (measured while walking at 0.3 m/s). A
    heightfield makes 3-9 contacts per foot where a plane or box makes one, each as stiff as a
    single one, so the ground felt several times stiffer there: a policy trained on that soft plane
    fell within 1.4 s on a perfectly flat heightfield. The stiffest stable setting at the 5 ms
    physics step (time constant = 2 x step, impedance 0.95..0.99) halves the sinking to ~1 cm at
    touchdown (0.3 m/s) and makes one and many contacts behave alike: the same policy then walks on flat
    heightfields, rough ground and rough slopes.
    """

    foot_radius: float = 0.016  # m, radius of Bolt's spherical foot mesh
    friction: float = 1.0  # sliding friction of the foot against the ground (ground has priority)
    solref_timeconst: float = 0.01  # s, >= 2 x physics step (MuJoCo's stability rule, checked by the scene)
    solref_dampratio: float = 1.0
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)  # MuJoCo solimp


@dataclass(frozen=True)
class RobotConfig:
    name: str = "bolt"
    urdf: str = EXAMPLE_ROBOT_DATA + "bolt_description/robots/bolt.urdf"
    mesh_dir: str = EXAMPLE_ROBOT_DATA + "bolt_description/meshes/stl"
    base_link: str = "base_link"
    # URDF joint order = action order = state order.
    joint_names: tuple[str, ...] = ("FL_HAA", "FL_HFE", "FL_KFE", "FR_HAA", "FR_HFE", "FR_KFE")
    foot_frames: tuple[str, str] = ("FL_FOOT", "FR_FOOT")  # (left, right)
    # Links whose contact with the ground means a fall (besides the feet).
    fall_links: tuple[str, ...] = ("base_link", "FL_UPPER_LEG", "FR_UPPER_LEG")
    # SRDF "standing" pose of Bolt, rad, joint order above.
    default_joint_pos: tuple[float, ...] = (-0.3, 0.78539816, -1.57079633, 0.3, 0.78539816, -1.57079633)
    kp: tuple[float, ...] = (4.0,) * 6  # N m / rad
    kd: tuple[float, ...] = (0.2,) * 6  # N m s / rad
    torque_limit: tuple[float, ...] = (2.7,) * 6  # N m
    joint_lower: tuple[float, ...] = (-0.6, -1.0, -2.6, -0.6, -1.0, -2.6)  # rad
    joint_upper: tuple[float, ...] = (0.6, 1.8, 0.0, 0.6, 1.8, 0.0)  # rad
    armature: tuple[float, ...] = (3.6e-4,) * 6  # kg m^2
    contact: ContactConfig = field(default_factory=ContactConfig)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n != 6:
            raise ConfigError(f"RobotConfig.joint_names: expected 6 joints (a 6-DOF biped), found {n}")
        if len(set(self.joint_names)) != n:
            raise ConfigError(f"RobotConfig.joint_names: duplicate names in {self.joint_names}")
        for name in ("default_joint_pos", "kp", "kd", "torque_limit", "joint_lower", "joint_upper", "armature"):
            value = getattr(self, name)
            if len(value) != n:
                raise ConfigError(f"RobotConfig.{name}: expected {n} values (one per joint), found {len(value)}")
            if not np.all(np.isfinite(value)):
                raise ConfigError(f"RobotConfig.{name}: expected finite values, found {value}")
        for name in ("kp", "torque_limit"):
            if min(getattr(self, name)) <= 0:
                raise ConfigError(f"RobotConfig.{name}: expected positive values, found {getattr(self, name)}")
        if min(self.kd) < 0 or min(self.armature) < 0:
            raise ConfigError("RobotConfig.kd/armature: expected non-negative values")
        lower, upper, q0 = map(np.asarray, (self.joint_lower, self.joint_upper, self.default_joint_pos))
        if np.any(lower >= upper):
            raise ConfigError(f"RobotConfig.joint_lower/joint_upper: expected lower < upper, found {lower} / {upper}")
        if np.any(q0 < lower) or np.any(q0 > upper):
            raise ConfigError(
                f"RobotConfig.default_joint_pos: expected inside [joint_lower, joint_upper], found {tuple(q0)}"
            )
        if len(self.foot_frames) != 2:
            raise ConfigError(f"RobotConfig.foot_frames: expected 2 (left, right), found {len(self.foot_frames)}")
        if self.contact.foot_radius <= 0:
            raise ConfigError(f"ContactConfig.foot_radius: expected > 0, found {self.contact.foot_radius}")
        dmin, dmax = self.contact.solimp[:2]
        if len(self.contact.solimp) != 5 or not 0 < dmin <= dmax < 1:
            raise ConfigError(
                f"ContactConfig.solimp: expected 5 values with 0 < dmin <= dmax < 1, found {self.contact.solimp}"
            )

    @property
    def urdf_path(self) -> Path:
        return resolve_resource(self.urdf, "RobotConfig.urdf")

    @property
    def mesh_path(self) -> Path:
        return resolve_resource(self.mesh_dir, "RobotConfig.mesh_dir")

    def to_dict(self) -> dict:
        return asdict(self)

    def identity_hash(self) -> str:
        """sha256 over the URDF bytes and this config: what a dataset's robot identity records."""
        digest = hashlib.sha256(self.urdf_path.read_bytes())
        digest.update(json.dumps(self.to_dict(), sort_keys=True).encode())
        return digest.hexdigest()


def resolve_resource(source: str, field_name: str) -> Path:
    """A file path, or ``example-robot-data:<relative path>`` inside that installed wheel."""
    if source.startswith(EXAMPLE_ROBOT_DATA):
        relative = source[len(EXAMPLE_ROBOT_DATA) :]
        try:
            dist = importlib.metadata.distribution("example-robot-data")
        except importlib.metadata.PackageNotFoundError as error:
            raise ConfigError(f"{field_name}: {source!r} needs the example-robot-data package") from error
        path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))) / relative
    else:
        path = Path(source).expanduser()
    if not path.exists():
        raise ConfigError(f"{field_name}: expected an existing file or folder, found no {path}")
    return path


def bolt() -> RobotConfig:
    return RobotConfig()
