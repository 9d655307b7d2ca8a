"""Worst-case braking manoeuvres simulated forward in time, independently of the formulas.

Every car moves with piecewise-constant acceleration, so each step is integrated exactly
(``x += v*h + a*h^2/2``) and the gap's minimum inside a step is the minimum of a quadratic
(end points or vertex), never a sample. Steps follow a fixed grid of ``dt`` but are split at
the events that change an acceleration: the end of the reaction time (which need not fall on
the grid) and each car's stopping time (so no car reverses). A fixed-step semi-implicit Euler
scheme, kept here only to show the pitfall in the report, gets both wrong.

All functions take numpy arrays (one element per manoeuvre) and broadcast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np


@dataclass(frozen=True)
class Manoeuvres:
    """True initial states of a batch of follower/leader pairs (arrays broadcast together).

    :param gap: initial gap, leader's rear to follower's front (m); < 0 is an overlap.
    :param v_follow: follower's true speed (m/s), >= 0.
    :param v_lead: leader's true speed (m/s), >= 0.
    """

    gap: np.ndarray | float
    v_follow: np.ndarray | float
    v_lead: np.ndarray | float
    t_react: float
    a_react: float
    b_follow: float
    b_lead: float


def _gap_minimum_in_step(
    gap: np.ndarray, closing_speed: np.ndarray, closing_accel: np.ndarray, h: np.ndarray
) -> np.ndarray:
    """Min over tau in [0, h] of gap - closing_speed*tau - closing_accel*tau^2/2."""
    end = gap - closing_speed * h - closing_accel * h**2 / 2
    lowest = np.minimum(gap, end)
    concave = closing_accel < 0
    vertex = np.where(concave, -closing_speed / np.where(concave, closing_accel, 1.0), -1.0)
    inside = concave & (vertex > 0) & (vertex < h)
    at_vertex = gap - closing_speed * vertex - closing_accel * vertex**2 / 2
    return np.where(inside, np.minimum(lowest, at_vertex), lowest)


@overload
def simulate_min_gap(m: Manoeuvres, dt: float = ..., record: Literal[False] = ...) -> np.ndarray: ...


@overload
def simulate_min_gap(
    m: Manoeuvres, dt: float = ..., *, record: Literal[True]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def simulate_min_gap(
    m: Manoeuvres, dt: float = 0.1, record: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest gap over the whole manoeuvre, by event-located exact steps.

    :returns: ``min_gap`` (array), or ``(min_gap, times, gaps)`` with ``record=True`` where
        ``times``/``gaps`` list the state after every step (for plots).
    """
    gap, v_f, v_l = (np.array(a, dtype=float) for a in np.broadcast_arrays(m.gap, m.v_follow, m.v_lead))
    t = np.zeros_like(gap)
    steps = np.zeros(gap.shape, dtype=np.int64)
    lowest = gap.copy()
    times, gaps = [t.copy()], [gap.copy()]
    while True:
        reacting = t < m.t_react
        a_f = np.where(reacting, m.a_react, np.where(v_f > 0, -m.b_follow, 0.0))
        a_l = np.where(v_l > 0, -m.b_lead, 0.0)
        done = ~reacting & (v_f == 0) & (v_l == 0)
        if done.all():
            break
        to_grid = (steps + 1) * dt - t
        to_reaction_end = np.where(reacting, m.t_react - t, np.inf)
        to_stop_f = np.where(a_f < 0, v_f / m.b_follow, np.inf)
        to_stop_l = np.where(a_l < 0, v_l / m.b_lead, np.inf)
        h = np.minimum.reduce([to_grid, to_reaction_end, to_stop_f, to_stop_l])
        h = np.where(done, 0.0, h)
        lowest = np.minimum(lowest, _gap_minimum_in_step(gap, v_f - v_l, a_f - a_l, h))
        gap = gap - (v_f * h + a_f * h**2 / 2) + (v_l * h + a_l * h**2 / 2)
        v_f = np.where(h == to_stop_f, 0.0, np.maximum(v_f + a_f * h, 0.0))
        v_l = np.where(h == to_stop_l, 0.0, np.maximum(v_l + a_l * h, 0.0))
        on_grid = h == to_grid
        steps = np.where(on_grid, steps + 1, steps)
        t = np.where(on_grid, steps * dt, np.where(h == to_reaction_end, m.t_react, t + h))
        if record:
            times.append(t.copy())
            gaps.append(gap.copy())
    if record:
        return lowest, np.array(times), np.array(gaps)
    return lowest


def simulate_min_gap_euler(m: Manoeuvres, dt: float = 0.1, horizon: float = 60.0) -> np.ndarray:
    """The naive scheme: semi-implicit Euler, reaction rounded to steps, gap only sampled.

    Kept to quantify the pitfall in the verification report; never used as an oracle.
    """
    gap, v_f, v_l = (np.array(a, dtype=float) for a in np.broadcast_arrays(m.gap, m.v_follow, m.v_lead))
    lowest = gap.copy()
    for k in range(int(round(horizon / dt))):
        a_f = m.a_react if k * dt < m.t_react else -m.b_follow
        v_f = np.maximum(v_f + a_f * dt, 0.0)
        v_l = np.maximum(v_l - m.b_lead * dt, 0.0)
        gap = gap - v_f * dt + v_l * dt
        lowest = np.minimum(lowest, gap)
    return lowest
