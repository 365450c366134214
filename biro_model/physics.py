"""Two ways to step N copies of one scene, behind one small interface (arrays in, arrays out).

- ``BatchPhysics``: mujoco.batch.Batch, persistent, stepping every robot on all cores in C.
- ``SerialPhysics``: one MjData (and MjModel copy) per robot, plain mj_step: the reference the
  batch is tested against, and the single env's backend.
Both expose (N, ...) arrays ``qpos``, ``qvel``, ``ctrl`` (writable state) and ``sensordata``,
``actuator_force`` (outputs of the last step).
"""

from __future__ import annotations

import copy

import mujoco
import mujoco.batch
import numpy as np


class BatchPhysics:
    def __init__(self, model: mujoco.MjModel, num: int, nthread: int = 0):
        self.model = model
        self.batch = mujoco.batch.Batch(model, num, nthread=nthread, persistent=True)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        self._sensordata = self.batch.bind("sensordata")
        self._actuator_force = self.batch.bind("actuator_force")
        self._friction: np.ndarray | None = None
        self._mass: np.ndarray | None = None

    @property
    def sensordata(self) -> np.ndarray:
        return self._sensordata

    @property
    def actuator_force(self) -> np.ndarray:
        return self._actuator_force

    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[ids], self.qvel[ids], self.ctrl[ids] = qpos, qvel, ctrl
        self.batch.forward(ids)

    def step(self, nstep: int) -> None:
        self.batch.step(nstep=nstep)

    def set_friction(self, ids: np.ndarray, geoms: np.ndarray, friction: np.ndarray) -> None:
        """Sliding friction (len(ids),) of the given geoms, per robot."""
        if self._friction is None:
            self._friction = self.batch.expand("geom_friction")
        self._friction[np.ix_(ids, geoms, np.array([0]))] = friction[:, None, None]

    def set_mass(self, ids: np.ndarray, body: int, mass: np.ndarray) -> None:
        if self._mass is None:
            self._mass = self.batch.expand("body_mass")
        self._mass[ids, body] = mass
        self.batch.set_const(ids)


class SerialPhysics:
    def __init__(self, model: mujoco.MjModel, num: int):
        self.models = [copy.deepcopy(model) for _ in range(num)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.qpos = np.zeros((num, model.nq))
        self.qvel = np.zeros((num, model.nv))
        self.ctrl = np.zeros((num, model.nu))
        self.sensordata = np.zeros((num, model.nsensordata))
        self.actuator_force = np.zeros((num, model.nu))

    def _pull(self, i: int) -> None:
        d = self.datas[i]
        self.qpos[i], self.qvel[i], self.sensordata[i], self.actuator_force[i] = (
            d.qpos,
            d.qvel,
            d.sensordata,
            d.actuator_force,
        )

    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> None:
        for k, i in enumerate(ids):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[k], qvel[k], ctrl[k]
            mujoco.mj_forward(m, d)
            self._pull(i)

    def step(self, nstep: int) -> None:
        for i, (m, d) in enumerate(zip(self.models, self.datas, strict=True)):
            d.qpos[:], d.qvel[:], d.ctrl[:] = self.qpos[i], self.qvel[i], self.ctrl[i]
            mujoco.mj_step(m, d, nstep=nstep)
            self._pull(i)

    def set_friction(self, ids: np.ndarray, geoms: np.ndarray, friction: np.ndarray) -> None:
        for k, i in enumerate(ids):
            self.models[i].geom_friction[geoms, 0] = friction[k]

    def set_mass(self, ids: np.ndarray, body: int, mass: np.ndarray) -> None:
        for k, i in enumerate(ids):
            self.models[i].body_mass[body] = mass[k]
            mujoco.mj_setConst(self.models[i], self.datas[i])
