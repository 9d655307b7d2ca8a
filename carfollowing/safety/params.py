"""Parameters of the safe distances, validated once so the formulas can trust them.

The names follow the Responsibility-Sensitive Safety model (Shalev-Shwartz, Shammah,
Shashua 2017, "On a Formal Model of Safe and Scalable Self-driving Cars", Def. 1): a
follower reacts for ``t_react`` (RSS's rho) accelerating at most ``a_react``
(RSS's a_max,accel), then brakes with *at least* its guaranteed deceleration
(b_min,brake); a leader may brake with *at most* its strongest deceleration
(b_max,brake). The ego is a follower of the front car and a leader of the rear car, so it
has both limits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from pomsrl.errors import check_known_keys
from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.monitor.safety.kinematics import PairParams

if TYPE_CHECKING:
    from pomsrl.cosim.scenario import Scenario

BRAKING_LIMITS = ("b_ego_min", "b_ego_max", "b_front_max", "b_rear_min")
"""The fields without defaults: each vehicle's braking, a fact of the scenario."""

SCENARIO_LIMITS: dict[str, str] = {
    "b_ego_min": "ego.a_max",
    "b_ego_max": "ego.a_max",
    "b_front_max": "front.a_max",
    "b_rear_min": "rear.b_max",
    "eps_v": "sensor.eps_v",
    "eps_d": "sensor.eps_d",
}
"""Which start value of the car-following scenario states each limit (instance.variable).

The ego's Vehicle FMU brakes at up to ``a_max`` and can always brake that hard, so it is both
its guaranteed and its strongest deceleration; the sensor's disturbance bounds are the
monitor's worst case."""


@dataclass(frozen=True)
class SafeDistanceParams:
    """Physical limits behind ``d_f_safe`` and ``d_b_safe`` (SI units).

    The braking limits have no defaults: they are facts of the vehicles, read from the
    scenario (:meth:`from_scenario`), so they are typed once, in the scenario file.

    :param b_ego_min: deceleration the ego guarantees when it brakes as a follower (m/s^2).
    :param b_ego_max: strongest deceleration of the ego when it leads the rear car (m/s^2),
        >= b_ego_min.
    :param b_front_max: strongest deceleration of the front car (m/s^2).
    :param b_rear_min: deceleration the rear car guarantees when it brakes (m/s^2).
    :param t_react: reaction time of every follower before it brakes (s), > 0: a sampled
        controller reacts one step later at the earliest.
    :param a_react: largest acceleration of a follower during its reaction (m/s^2), >= 0;
        0 reproduces the paper's assumption of constant speed.
    :param eps_v: bound on the disturbance of every measured speed (m/s), >= 0.
    :param eps_d: bound on the disturbance of every measured distance (m), >= 0.
    :param v_max: the speed limit in the paper's rear formula (m/s), > 0; the derived
        formulas do not use it.
    """

    b_ego_min: float
    b_ego_max: float
    b_front_max: float
    b_rear_min: float
    t_react: float = 1.0
    a_react: float = 0.0
    eps_v: float = 0.0
    eps_d: float = 0.0
    v_max: float = 40.0

    def __post_init__(self) -> None:
        problems = self.problems()
        if problems:
            raise SafeDistanceError("invalid SafeDistanceParams: " + "; ".join(problems))

    @classmethod
    def uniform(cls, a_max: float, **others: float) -> SafeDistanceParams:
        """Every car brakes with the same ``a_max``, as the paper assumes (``others`` may override one)."""
        return cls(**{**dict.fromkeys(BRAKING_LIMITS, a_max), **others})

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], where: str = "safe-distance parameters") -> SafeDistanceParams:
        """Build from a TOML-like table; unknown or missing keys are refused by name."""
        check_known_keys(table, [f.name for f in fields(cls)], f"in {where}", SafeDistanceError)
        missing = [name for name in BRAKING_LIMITS if name not in table]
        if missing:
            raise SafeDistanceError(
                f"{where}: missing the braking limit(s) {', '.join(missing)} (m/s2); "
                "they have no defaults (read them from a scenario with from_scenario)"
            )
        return cls(**table)

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, overrides: Mapping[str, Any] | None = None, where: str = "safe-distance parameters"
    ) -> SafeDistanceParams:
        """The limits a scenario's start values state (:data:`SCENARIO_LIMITS`), then ``overrides``.

        A limit the scenario does not state must be in ``overrides``; a limit the scenario
        randomises per episode has no single value and is refused. ``where`` names the
        overrides in messages.
        """
        overrides = dict(overrides or {})
        check_known_keys(overrides, [f.name for f in fields(cls)], f"in {where}", SafeDistanceError)
        randomised = {f"{item.target.instance}.{item.target.variable}" for item in scenario.randomize}
        table: dict[str, Any] = {}
        for name, reference in SCENARIO_LIMITS.items():
            if name in overrides:
                continue
            if reference in randomised:
                raise SafeDistanceError(
                    f"scenario {scenario.name}: {reference} is randomised per episode, so the safe distance's "
                    f"{name} has no single value; give {name} in the safe-distance parameters"
                )
            instance, _, variable = reference.partition(".")
            value = scenario.instances[instance].parameters.get(variable) if instance in scenario.instances else None
            if value is not None:
                table[name] = float(value)
        table.update(overrides)
        missing = [name for name in BRAKING_LIMITS if name not in table]
        if missing:
            stated = ", ".join(f"{name} from {SCENARIO_LIMITS[name]}" for name in missing)
            raise SafeDistanceError(
                f"scenario {scenario.name} does not state the braking limit(s) the safe distances need "
                f"({stated}); set those start values in the scenario or give {', '.join(missing)} in the "
                "safe-distance parameters"
            )
        return cls.from_mapping(table, f"scenario {scenario.name}")

    def problems(self) -> list[str]:
        """Every reason these values are unusable, each naming the field and the fix."""
        found = []
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                found.append(f"{field.name}={value!r} must be a number")
            elif not math.isfinite(value):
                found.append(f"{field.name}={value!r} must be finite")
        if found:
            return found
        positive = {
            "t_react": "a zero reaction time would let the ego follow at zero gap; use at least the control step dt",
            "b_ego_min": "a car that cannot brake has no safe distance",
            "b_ego_max": "give the strongest braking as a positive deceleration",
            "b_front_max": "give the strongest braking as a positive deceleration",
            "b_rear_min": "a car that cannot brake has no safe distance",
            "v_max": "the paper's rear formula needs the road's speed limit",
        }
        for name, why in positive.items():
            value = getattr(self, name)
            if value <= 0:
                found.append(f"{name}={value!r} must be > 0 ({why})")
        for name in ("a_react", "eps_v", "eps_d"):
            value = getattr(self, name)
            if value < 0:
                found.append(f"{name}={value!r} must be >= 0 (it is a bound, not a signed value)")
        if self.b_ego_min > self.b_ego_max:
            found.append(
                f"b_ego_min={self.b_ego_min!r} exceeds b_ego_max={self.b_ego_max!r}: the ego "
                "cannot guarantee more braking than its strongest; swap or lower them"
            )
        return found

    def pair(self, signal: str) -> PairParams:
        """The follower/leader limits behind ``d_f_safe`` (ego follows) or ``d_b_safe`` (ego leads)."""
        if signal == "d_f_safe":
            b_follow, b_lead = self.b_ego_min, self.b_front_max
        elif signal == "d_b_safe":
            b_follow, b_lead = self.b_rear_min, self.b_ego_max
        else:
            raise SafeDistanceError(f"unknown safe-distance signal {signal!r}; known: 'd_f_safe', 'd_b_safe'")
        return PairParams(self.t_react, self.a_react, b_follow, b_lead, self.eps_v, self.eps_d)

    def paper_a_max(self) -> float:
        """The single braking limit of the paper's formulas; refuses per-car limits."""
        braking = {
            "b_ego_min": self.b_ego_min,
            "b_ego_max": self.b_ego_max,
            "b_front_max": self.b_front_max,
            "b_rear_min": self.b_rear_min,
        }
        if len(set(braking.values())) != 1:
            listed = ", ".join(f"{k}={v!r}" for k, v in braking.items())
            raise SafeDistanceError(
                f"the paper's formulas have one braking limit a_max but got {listed}; "
                "build the parameters with SafeDistanceParams.uniform(a_max=...) for variant 'paper'"
            )
        if self.a_react != 0:
            raise SafeDistanceError(
                f"the paper's formulas assume constant speed during the reaction but got "
                f"a_react={self.a_react!r}; set a_react=0 for variant 'paper'"
            )
        return self.b_ego_min
