"""Meta-World's own scripted policies as experts: ``--expert metaworld:TASK``."""

from __future__ import annotations

import numpy as np

from dadagger.envs.metaworld import INSTALL, tasks
from dadagger.errors import UserError


class MetaWorldScripted:
    """``metaworld.policies``' hand-written controller of ``task``, on the observation; its
    actions clipped to the action space [-1, 1], as the env clips what it executes."""

    uses_privileged = False

    def __init__(self, task: str) -> None:
        try:
            from metaworld.policies import ENV_POLICY_MAP
        except ImportError:
            raise UserError(f"--expert metaworld:{task} needs Meta-World: {INSTALL}") from None
        if task not in ENV_POLICY_MAP:
            raise UserError(f"--expert metaworld:{task}: not a Meta-World task ({tasks()})")
        self.task, self.policy = task, ENV_POLICY_MAP[task]()

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        actions = [self.policy.get_action(np.asarray(o, np.float64)) for o in inputs]
        return np.clip(np.asarray(actions, np.float32), -1.0, 1.0)
