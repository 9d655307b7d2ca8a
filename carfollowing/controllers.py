"""Built-in baseline ego controllers, so the whole loop runs before any learning exists.

A controller maps the current named signals to the scenario's actions in physical units
(``{"acceleration": m/s2, "steering": rad}``). They read only measured signals (``d_f``,
``v``, ``v_f``, ``lat_offset``), as a learned policy would, and declare the unit of each action
they write (``drives``), so that :func:`make_controller` refuses a scenario whose action is
something else (a throttle fraction is no acceleration).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from pomsrl.carfollowing.defaults import ROAD_SPEED_LIMIT
from pomsrl.cosim.controller import Controller, check_action_units
from pomsrl.cosim.errors import ScenarioError

if TYPE_CHECKING:
    from pomsrl.cosim.scenario import Action

CAR_ACTION_UNITS: Mapping[str, str] = {"acceleration": "m/s2", "steering": "rad"}
"""What every baseline here writes: a longitudinal acceleration and a front-wheel angle."""


@dataclass(frozen=True)
class ConstantController:
    """Constant acceleration and steering (0 by default: coast straight ahead)."""

    acceleration: float = 0.0
    steering: float = 0.0
    required_signals: tuple[str, ...] = ()
    drives: ClassVar[Mapping[str, str]] = CAR_ACTION_UNITS

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        return {"acceleration": self.acceleration, "steering": self.steering}


@dataclass(frozen=True)
class LaneKeeper:
    """Steering back to the lane centre: ``-k_lat * lat_offset - k_heading * psi`` (rad)."""

    k_lat: float = 0.02
    k_heading: float = 0.3

    def steer(self, signals: Mapping[str, float]) -> float:
        return -self.k_lat * signals["lat_offset"] - self.k_heading * signals["psi"]


@dataclass(frozen=True)
class IDMController:
    """Intelligent Driver Model on the measured front gap, plus lane keeping.

    IDM (Treiber, Hennecke & Helbing 2000):
    ``a = a_max * (1 - (v/v0)^delta - (s*/s)^2)``,
    ``s* = s0 + v*T + v*(v - v_f) / (2*sqrt(a_max*b))``, with the road's speed limit as v0.
    Steering is the :class:`LaneKeeper`. The result is not clipped here: the scenario's action
    range and the vehicle's own limits do that.
    """

    desired_speed: float = ROAD_SPEED_LIMIT
    time_headway: float = 1.5
    min_gap: float = 2.0
    max_acceleration: float = 1.5
    comfortable_deceleration: float = 2.0
    delta: float = 4.0
    lane: LaneKeeper = LaneKeeper()
    required_signals: tuple[str, ...] = ("d_f", "v", "v_f", "lat_offset", "psi")
    drives: ClassVar[Mapping[str, str]] = CAR_ACTION_UNITS

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        v, gap = max(0.0, signals["v"]), max(1e-3, signals["d_f"])
        interaction = (
            v * (v - signals["v_f"]) / (2.0 * math.sqrt(self.max_acceleration * self.comfortable_deceleration))
        )
        desired_gap = self.min_gap + max(0.0, v * self.time_headway + interaction)
        acceleration = self.max_acceleration * (1.0 - (v / self.desired_speed) ** self.delta - (desired_gap / gap) ** 2)
        return {"acceleration": acceleration, "steering": self.lane.steer(signals)}


@dataclass(frozen=True)
class StopController:
    """Brake comfortably to a standstill and stand in the lane: the "do nothing useful" baseline.

    A task reward that pays this as much as driving (as the paper's does) teaches an agent to stop.
    """

    deceleration: float = 2.0
    lane: LaneKeeper = LaneKeeper()
    required_signals: tuple[str, ...] = ("v", "lat_offset", "psi")
    drives: ClassVar[Mapping[str, str]] = CAR_ACTION_UNITS

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        return {"acceleration": -self.deceleration if signals["v"] > 0.0 else 0.0, "steering": self.lane.steer(signals)}


CONTROLLERS = {"idm": IDMController, "stop": StopController, "constant": ConstantController}
"""Baseline controllers by the name ``pomsrl simulate --controller`` accepts."""

BASELINES = ("idm", "stop", "mpc", "oracle")
"""The controllers ``pomsrl evaluate --baseline`` scores an agent against: ``mpc`` and ``oracle``
(:mod:`pomsrl.carfollowing.mpc`, :mod:`pomsrl.carfollowing.oracle`) are built per environment
by :func:`pomsrl.carfollowing.baselines.baseline_policy`."""


def make_controller(name: str, signal_names: tuple[str, ...], actions: Mapping[str, Action]) -> Controller:
    """Build a baseline controller by name and check the scenario provides what it reads, and
    declares each action it writes in the unit it writes
    (:func:`~pomsrl.cosim.controller.check_action_units`)."""
    if name not in CONTROLLERS:
        raise ScenarioError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    baseline = CONTROLLERS[name]()
    check_action_units(name, baseline.drives, actions)
    controller: Controller = baseline
    missing = [s for s in controller.required_signals if s not in signal_names]
    if missing:
        raise ScenarioError(
            f"controller {name!r} reads the signals {', '.join(missing)}, which the scenario does not "
            f"define in [signals] (it defines: {', '.join(signal_names) or 'none'})"
        )
    return controller
