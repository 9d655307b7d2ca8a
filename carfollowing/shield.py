"""The car-following safety shield (the paper's "enforced execution"), off by default.

Before an action is executed the shield predicts the front constraint of the spec one step
ahead, ``d_f(t+dt) > d_f_safe(v(t+dt), v_f(t+dt))``, under the worst case the safe distance
itself assumes for the leader (braking at ``b_front_max``) and the proposed acceleration held
for the step (constant-acceleration kinematics, no car reverses). If the prediction violates the
constraint, the acceleration is lowered to the largest value that satisfies it (bisection:
the margin falls monotonically with the acceleration), or to full braking if none does.
Steering is never changed, and neither is the rear constraint: under the safe-distance model
the rear gap is the rear driver's responsibility, and braking for the front always wins.

The shield reads the newest state of the observation (the agent's h-history ends with it),
decoding it with the environment's feature scales, so it works for any history length.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pomsrl.carfollowing.env import FEATURES, CarFollowingEnv

_SCALE = dict(FEATURES)
_INDEX = {name: i for i, (name, _) in enumerate(FEATURES)}
BISECTION_STEPS = 30


def travel(v: float, a: float, dt: float) -> tuple[float, float]:
    """Distance and end speed after ``dt`` at constant acceleration ``a``, stopping at v = 0."""
    if a < 0.0 and v + a * dt < 0.0:
        t_stop = v / -a
        return v * t_stop + 0.5 * a * t_stop * t_stop, 0.0
    return v * dt + 0.5 * a * dt * dt, v + a * dt


@dataclass
class CarFollowingShield:
    """Clamp the ego's acceleration so the front safe distance holds one step ahead.

    :param dt: the control step (s).
    :param scale: maps the normalised acceleration action in [-1, 1] to m/s2.
    :param acceleration_index: position of the acceleration in the action vector.
    :param d_f_safe: the monitor's derived ``d_f_safe(v, v_f)``.
    :param b_front_max: the leader's strongest deceleration (m/s2), as in the safe distance.
    """

    dt: float
    scale: Callable[[float], float]
    acceleration_index: int
    d_f_safe: Callable[[float, float], float]
    b_front_max: float

    @classmethod
    def from_env(cls, env: CarFollowingEnv) -> CarFollowingShield:
        """Build the shield from an environment's scenario and safe-distance settings."""
        actions = env.scenario.actions
        if "acceleration" not in actions:
            raise ValueError("the car-following shield needs an action named 'acceleration' in the scenario")
        signal = next(s for s in env.derived_signals if s.name == "d_f_safe")
        return cls(
            dt=env.scenario.dt,
            scale=actions["acceleration"].scale,
            acceleration_index=list(actions).index("acceleration"),
            d_f_safe=lambda v, v_f: float(signal.function(v, v_f)),
            b_front_max=env.safe_distance_params.b_front_max,
        )

    def margin(self, d_f: float, v: float, v_f: float, normalised_acceleration: float) -> float:
        """Predicted d_f - d_f_safe after one step with this acceleration."""
        ego_distance, v_next = travel(v, self.scale(normalised_acceleration), self.dt)
        front_distance, v_f_next = travel(v_f, -self.b_front_max, self.dt)
        return d_f + front_distance - ego_distance - self.d_f_safe(v_next, v_f_next)

    def __call__(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        state = np.asarray(observation, dtype=np.float64).reshape(-1)[-len(FEATURES) :]
        d_f, v, v_f = (state[_INDEX[n]] * _SCALE[n] for n in ("d_f", "v", "v_f"))
        proposed = float(action[self.acceleration_index])
        if self.margin(d_f, v, v_f, proposed) >= 0.0:
            return action
        low, high = -1.0, proposed  # margin(low) >= 0 is the hope; bisect for the largest safe value
        if self.margin(d_f, v, v_f, low) < 0.0:
            safe = low
        else:
            for _ in range(BISECTION_STEPS):
                middle = 0.5 * (low + high)
                low, high = (middle, high) if self.margin(d_f, v, v_f, middle) >= 0.0 else (low, middle)
            safe = low
        clamped = np.array(action, dtype=np.float32, copy=True)
        clamped[self.acceleration_index] = safe
        return clamped


SHIELDS = {"car-following": CarFollowingShield.from_env}
"""Shields by the name ``[train] shield`` accepts."""
