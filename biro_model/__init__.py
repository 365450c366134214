"""The robot, its terrains, the walking env and THE observation/action contract."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering on the CPU; set before mujoco loads

import gymnasium

if "BiRoWalk-v0" not in gymnasium.registry:
    gymnasium.register(id="BiRoWalk-v0", entry_point="biro_model.walk_env:BiRoWalkEnv")
