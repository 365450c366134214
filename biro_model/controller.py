"""The one interface every controller implements (teachers, diffusion policy, baselines).

    controller.reset(ids)                       robots ``ids`` start new episodes
    targets = controller.act(observations, info)   (N, 150) contract observations -> (N, 6) rad

``info`` is BatchWalkEnv.info(): privileged simulator state that a teacher may read (document
what it reads); learned policies use only the observations. A controller that needs the env
itself (a model-based teacher reading the terrain map) may define ``bind(env)``, called once per
env before its first reset.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    name: str

    def reset(self, ids: np.ndarray) -> None: ...

    def act(self, observations: np.ndarray, info: dict) -> np.ndarray: ...
