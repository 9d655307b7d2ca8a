"""The car-following safety shield (the paper's "enforced execution"), off by default.

Before an action is executed the shield predicts the spec's constraints one step ahead and
clamps what would break them; a proposal that keeps them passes unchanged.

**Acceleration** (front constraint): ``d_f(t+dt) > d_f_safe(v(t+dt), v_f(t+dt))`` under the
worst case the safe distance itself assumes for the leader (braking at ``b_front_max``) and the
proposed acceleration held for the step (constant-acceleration kinematics, no car reverses).
If the prediction violates it, the acceleration is lowered to the largest value that
satisfies it (bisection: the margin falls monotonically with the acceleration), or to full
braking if none does. The rear constraint is left alone: under the safe-distance model the
rear gap is the rear driver's responsibility, and braking for the front always wins.

**Steering** (lane clause): the ego's kinematic bicycle (the Vehicle FMU's equations, rear-axle
reference, front bumper ``d = length - rear_overhang`` ahead) is advanced one step with the
proposed wheel angle, then full counter-steer is applied until the heading is back to zero;
the largest lateral offset of the front bumper on that path must stay within the lane clause's
bound. Otherwise the wheel angle is moved towards full counter-steer, by bisection, to the
first angle that keeps it. So the shield never lets the car into a heading it cannot recover
from within the lane.

The shield reads the newest state of the observation (the agent's h-history ends with it),
decoding it with the environment's signal scales, so it works for any history length. It runs
on pomsrl/CarFollowing-v0 and on any task whose observation holds ``d_f``, ``v``, ``v_f``,
``lat_offset`` and ``psi`` (the car-following task file): the layout comes from the
environment, the ego's geometry from the instance its heading signal ``psi`` is read from (no
instance name is assumed), the leader's braking limit from the environment's safe distances.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pomsrl.carfollowing.defaults import LANE_MARGIN
from pomsrl.carfollowing.env import FEATURES
from pomsrl.cosim.errors import ScenarioError
from pomsrl.monitor.derived import as_derived

BISECTION_STEPS = 30
READS = ("d_f", "v", "v_f", "lat_offset", "psi")
"""The signals of the newest observed state the shield decodes."""


def travel(v: float, a: float, dt: float) -> tuple[float, float]:
    """Distance and end speed after ``dt`` at constant acceleration ``a``, stopping at v = 0."""
    if a < 0.0 and v + a * dt < 0.0:
        t_stop = v / -a
        return v * t_stop + 0.5 * a * t_stop * t_stop, 0.0
    return v * dt + 0.5 * a * dt * dt, v + a * dt


@dataclass(frozen=True)
class Bicycle:
    """The geometry of the ego's kinematic bicycle (from the scenario's start values)."""

    wheelbase: float
    front: float
    """Rear axle to front bumper (m): ``length - rear_overhang``."""

    def after_arc(self, lateral: float, heading: float, arc: float, wheel_angle: float) -> tuple[float, float]:
        """Front-bumper lateral offset and heading after driving ``arc`` metres at ``wheel_angle``."""
        curvature = math.tan(wheel_angle) / self.wheelbase
        half = 0.5 * curvature * arc
        sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
        rear = lateral - self.front * math.sin(heading) + arc * sinc * math.sin(heading + half)
        heading += curvature * arc
        return rear + self.front * math.sin(heading), heading

    def recovery_peak(self, lateral: float, heading: float, max_wheel_angle: float) -> float:
        """Largest |front-bumper offset| while full counter-steer brings the heading back to 0."""
        if heading == 0.0:
            return abs(lateral)
        curvature = math.tan(max_wheel_angle) / self.wheelbase
        arc = abs(heading) / curvature
        peak = abs(lateral)
        for fraction in (0.25, 0.5, 0.75, 1.0):  # the path is smooth: a few points bound its peak
            offset, _ = self.after_arc(lateral, heading, fraction * arc, -math.copysign(max_wheel_angle, heading))
            peak = max(peak, abs(offset))
        return peak


@dataclass
class CarFollowingShield:
    """Clamp the ego's acceleration and steering so the spec holds one step ahead.

    :param dt: the control step (s).
    :param acceleration: maps the normalised acceleration action in [-1, 1] to m/s2.
    :param acceleration_index: position of the acceleration in the action vector.
    :param d_f_safe: the monitor's derived ``d_f_safe(v, v_f)``.
    :param b_front_max: the leader's strongest deceleration (m/s2), as in the safe distance.
    :param steering: maps the normalised steering action to the wheel angle (rad), or None.
    :param steering_index: position of the steering in the action vector.
    :param bicycle: the ego's geometry.
    :param lane_margin: largest |lateral offset| the lane clause allows (m).
    :param lateral_reserve: kept free of the lane margin (m), for what the one-step model leaves
        out (the speed changing within the step); measured overshoot without it: 2 mm.
    """

    dt: float
    acceleration: Callable[[float], float]
    acceleration_index: int
    d_f_safe: Callable[[float, float], float]
    b_front_max: float
    steering: Callable[[float], float] | None = None
    steering_index: int = 1
    bicycle: Bicycle = Bicycle(2.7, 3.6)
    lane_margin: float = LANE_MARGIN
    lateral_reserve: float = 0.05
    layout: tuple[tuple[str, float], ...] = FEATURES
    """The observed state: (signal, scale) in order (pomsrl/CarFollowing-v0's, or a task's)."""

    @classmethod
    def from_env(cls, env: Any) -> CarFollowingShield:
        """Build the shield from a car-following environment (pomsrl/CarFollowing-v0 or a task on
        a car-following scenario): its scenario, observation layout and safe distances."""
        from pomsrl.carfollowing.safety import SafeDistanceParams

        scenario = env.scenario
        actions = scenario.actions
        if "acceleration" not in actions:
            raise ValueError("the car-following shield needs an action named 'acceleration' in the scenario")
        layout = tuple(env.task.observation) if hasattr(env, "task") else FEATURES
        missing = [name for name in READS if name not in dict(layout)]
        signal = next((s for s in env.derived_signals if s.name == "d_f_safe"), None)
        if missing or signal is None:
            raise ValueError(
                "the car-following shield reads "
                + (f"{', '.join(missing)} from the observation" if missing else "d_f_safe from the derived signals")
                + ", which this environment does not have"
            )
        d_f_safe = as_derived(signal)
        if set(d_f_safe.inputs) - {"v", "v_f"}:
            raise ValueError(f"the car-following shield predicts d_f_safe from v and v_f; it reads {d_f_safe.inputs}")
        limits = getattr(env, "safe_distance_params", None) or SafeDistanceParams.from_scenario(scenario)
        ego = _ego_parameters(scenario)
        names = list(actions)
        return cls(
            dt=scenario.dt,
            acceleration=actions["acceleration"].scale,
            acceleration_index=names.index("acceleration"),
            d_f_safe=lambda v, v_f: float(d_f_safe.function(*({"v": v, "v_f": v_f}[n] for n in d_f_safe.inputs))),
            b_front_max=limits.b_front_max,
            steering=actions["steering"].scale if "steering" in actions else None,
            steering_index=names.index("steering") if "steering" in actions else 0,
            bicycle=Bicycle(float(ego["wheelbase"]), float(ego["length"]) - float(ego["rear_overhang"])),
            layout=layout,
        )

    def margin(self, d_f: float, v: float, v_f: float, normalised_acceleration: float) -> float:
        """Predicted d_f - d_f_safe after one step with this acceleration."""
        ego_distance, v_next = travel(v, self.acceleration(normalised_acceleration), self.dt)
        front_distance, v_f_next = travel(v_f, -self.b_front_max, self.dt)
        return d_f + front_distance - ego_distance - self.d_f_safe(v_next, v_f_next)

    def lateral_margin(self, lateral: float, heading: float, v: float, normalised_steering: float) -> float:
        """Lane margin left after one step with this steering and a full counter-steer recovery
        (infinite for a scenario without a steering action)."""
        if self.steering is None:
            return math.inf
        offset, heading = self.bicycle.after_arc(lateral, heading, v * self.dt, self.steering(normalised_steering))
        peak = self.bicycle.recovery_peak(offset, heading, abs(self.steering(1.0)))
        return self.lane_margin - self.lateral_reserve - peak

    def __post_init__(self) -> None:
        position = {name: (i, scale) for i, (name, scale) in enumerate(self.layout)}
        self._decode = [position[name] for name in READS]  # (index, scale) of each signal read, per step

    def __call__(self, observation: np.ndarray, action: np.ndarray) -> np.ndarray:
        state = np.asarray(observation, dtype=np.float64).reshape(-1)[-len(self.layout) :]
        d_f, v, v_f, lateral, heading = (state[i] * scale for i, scale in self._decode)
        clamped = None
        index = self.acceleration_index
        if self.margin(d_f, v, v_f, float(action[index])) < 0.0:
            clamped = np.array(action, dtype=np.float32, copy=True)
            clamped[index] = _largest_safe(lambda a: self.margin(d_f, v, v_f, a), -1.0, float(action[index]))
        if self.steering is not None:
            index = self.steering_index
            proposed = float(action[index])
            if self.lateral_margin(lateral, heading, v, proposed) < 0.0:
                # Counter-steer against the side the car is heading (or drifting) to.
                away = -1.0 if math.sin(heading) * v * self.dt + lateral > 0.0 else 1.0
                clamped = np.array(action if clamped is None else clamped, dtype=np.float32, copy=True)
                clamped[index] = _largest_safe(lambda s: self.lateral_margin(lateral, heading, v, s), away, proposed)
        return action if clamped is None else clamped


def _ego_parameters(scenario: Any) -> dict[str, Any]:
    """The start values of the instance the heading ``psi`` is read from: the ego's geometry."""
    heading = scenario.signals.get("psi")
    instances = {ref.instance for ref in getattr(heading, "references", ())}
    if len(instances) != 1:
        raise ScenarioError("the car-following shield finds the ego as the instance of the signal psi (its heading)")
    parameters = scenario.instances[instances.pop()].parameters
    needed = [name for name in ("wheelbase", "length", "rear_overhang") if name not in parameters]
    if needed:
        raise ScenarioError(f"the car-following shield needs the ego's {', '.join(needed)} as start values")
    return dict(parameters)


def _largest_safe(margin: Callable[[float], float], safest: float, proposed: float) -> float:
    """The value between ``safest`` and ``proposed`` closest to ``proposed`` with margin >= 0
    (bisection on a margin that falls monotonically from ``safest`` to ``proposed``), or
    ``safest`` itself when even it does not keep the margin."""
    if margin(safest) < 0.0:
        return safest
    low, high = safest, proposed
    for _ in range(BISECTION_STEPS):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if margin(middle) >= 0.0 else (low, middle)
    return low
