"""The privileged Car Racing expert ``car-racing-pid``: pure pursuit on the true pose, yaw-damped.

Stateless and vectorised: it steers from ``info["expert_input"]`` records alone, so it can label
any batch of recorded states offline, without the simulator.
"""

from __future__ import annotations

import numpy as np

from dadagger.envs.car_racing import EXPERT_INPUT_FIELDS, LOOKAHEAD

_FIELD = {name: i for i, name in enumerate(EXPERT_INPUT_FIELDS)}
WHEELBASE = 3.24  # front to rear axle of Gymnasium's car: (80 + 82) * SIZE units


class CarRacingPID:
    """Steer toward the centre-line point ``lookahead`` units ahead, plus heading-rate damping.

    Pure pursuit: the arc through the car and the target point has curvature
    ``2 * sin(alpha) / distance`` (``alpha``: the target's bearing from the car's heading);
    the front-wheel angle for that curvature is ``atan(wheelbase * curvature)``, which is also
    the steering command, because Gymnasium turns the front wheels toward ``command`` radians
    (within its +-0.4 rad lock). A target behind the car (``|alpha| > pi/2``) gets full lock
    toward its side. ``yaw_damping`` times the heading-error rate is added (a D term): it damps
    the weaving that steering noise excites, so states visited by a clumsy learner still get
    calm labels. Measured lap success: ``results/car-racing-expert/``.

    Examples:
        >>> import numpy as np
        >>> expert = CarRacingPID()
        >>> expert(np.zeros((2, len(EXPERT_INPUT_FIELDS)), dtype=np.float32)).shape
        (2, 1)
    """

    uses_privileged = True

    def __init__(self, *, lookahead: float = 10.0, yaw_damping: float = 0.08) -> None:
        if lookahead not in LOOKAHEAD:
            raise ValueError(f"lookahead must be one of {LOOKAHEAD}, got {lookahead}")
        self.lookahead = lookahead
        self.yaw_damping = yaw_damping
        self._right = _FIELD[f"ahead{int(lookahead)}_right"]
        self._fwd = _FIELD[f"ahead{int(lookahead)}_fwd"]
        self._rate = _FIELD["heading_error_rate"]

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        inputs = np.asarray(inputs, dtype=np.float64)
        if inputs.ndim != 2 or inputs.shape[1] != len(EXPERT_INPUT_FIELDS):
            raise ValueError(
                f"expected expert inputs of shape (N, {len(EXPERT_INPUT_FIELDS)}) "
                f"(CarRacing-v0's info['expert_input']), got {inputs.shape}"
            )
        right, fwd = inputs[:, self._right], inputs[:, self._fwd]
        bearing = np.arctan2(right, fwd)
        sin_bearing = np.where(np.abs(bearing) > np.pi / 2, np.sign(bearing), np.sin(bearing))
        distance = np.maximum(np.hypot(right, fwd), 1e-6)
        wheel_angle = np.arctan(WHEELBASE * 2.0 * sin_bearing / distance)
        steer = wheel_angle + self.yaw_damping * inputs[:, self._rate]
        return np.clip(steer, -1.0, 1.0).astype(np.float32)[:, None]
