"""The safe-distance derivation in CasADi SX, from piecewise-constant-acceleration kinematics.

Setting (one pair): a follower and a leader on a line, the leader ahead by the gap ``d``.
The worst case the follower must survive (RSS, Shalev-Shwartz et al. 2017, Def. 1) is: the
leader brakes at once with its strongest deceleration ``b_lead``; the follower keeps
accelerating at ``a_react`` for ``t_react``, then brakes with its guaranteed ``b_follow``.
Each car's braking phase ends at its stopping time, after which it stands still (no car
reverses). With ``D(t) = x_follow(t) - x_lead(t)`` the distance the follower gains, the
gap at time t is ``d - D(t)`` and the smallest safe gap is ``max over t >= 0 of D(t)``.

Why a maximum over the whole manoeuvre: ``D`` is piecewise quadratic, and when the
follower brakes harder than the leader the relative speed falls to zero *before* the cars
stop, so the closest approach is earlier than rest and the at-rest (RSS) formula is too
small. The maximum of a piecewise quadratic lies at a piece boundary or where ``D' = 0``
inside a piece, i.e. where the two cars' speeds are equal; both are enumerated here from
the phase lists, so nothing is typed in by hand except the phases themselves.

Disturbance: measured speeds are within ``eps_v`` of the true ones and measured gaps
within ``eps_d``. Every ``x_follow(t)`` grows with the follower's initial speed and every
``x_lead(t)`` with the leader's, so ``max_t D`` is non-decreasing in the follower's speed
and non-increasing in the leader's: the worst case over the disturbance box is its corner
(follower ``+eps_v``, leader ``-eps_v``, each clipped at 0 because true speeds are not
negative) and the measured gap must exceed the true requirement by ``eps_d``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class PairParams:
    """The limits of one follower/leader pair (SI units), in the order of :data:`PAIR_INPUTS`."""

    t_react: float
    a_react: float
    b_follow: float
    b_lead: float
    eps_v: float
    eps_d: float


# Inputs of the pair function, in order; the speeds are the *measured* ones.
PAIR_INPUTS: tuple[str, ...] = (
    "v_follow",
    "v_lead",
    "t_react",
    "a_react",
    "b_follow",
    "b_lead",
    "eps_v",
    "eps_d",
)


@dataclass(frozen=True)
class Phase:
    """One constant-acceleration stretch of a car's motion, ``start <= t <= end``."""

    start: ca.SX
    end: ca.SX
    v0: ca.SX
    accel: ca.SX

    def duration_until(self, t: ca.SX) -> ca.SX:
        """Time spent in this phase by time ``t`` (0 before it, its length after it)."""
        return ca.fmin(ca.fmax(t - self.start, 0), self.end - self.start)

    def speed_line(self) -> tuple[ca.SX, ca.SX]:
        """``(c, a)`` with the phase's speed ``c + a*t`` as a function of absolute time."""
        return self.v0 - self.accel * self.start, self.accel


def follower_phases(v: ca.SX, t_react: ca.SX, a_react: ca.SX, b_follow: ca.SX) -> list[Phase]:
    """Reaction at ``+a_react`` for ``t_react``, then braking at ``-b_follow`` to a stop."""
    v_react_end = v + a_react * t_react
    stop = t_react + v_react_end / b_follow
    return [
        Phase(ca.SX(0), t_react, v, a_react),
        Phase(t_react, stop, v_react_end, -b_follow),
    ]


def leader_phases(v: ca.SX, b_lead: ca.SX) -> list[Phase]:
    """Braking at ``-b_lead`` from the start to a stop."""
    return [Phase(ca.SX(0), v / b_lead, v, -b_lead)]


def position(phases: list[Phase], t: ca.SX) -> ca.SX:
    """Distance travelled by time ``t``: each phase contributes ``v0*tau + accel*tau^2/2``.

    Clipping ``tau`` to the phase keeps the formula exact for every ``t >= 0``, including
    after the stop, which is what lets any candidate time below be evaluated safely.
    """
    total = ca.SX(0)
    for phase in phases:
        tau = phase.duration_until(t)
        total += phase.v0 * tau + phase.accel * tau**2 / 2
    return total


def candidate_times(follow: list[Phase], lead: list[Phase]) -> list[ca.SX]:
    """Every time at which ``D`` can have its maximum: phase boundaries and equal speeds.

    For each pair of phases with different accelerations the equal-speed time is solved
    from the two speed lines; when the accelerations are equal the speeds are parallel and
    the pair adds no stationary point (the candidate collapses to t = 0).
    """
    times = [ca.SX(0)]
    for phase in follow + lead:
        for boundary in (phase.start, phase.end):
            if not any(ca.is_equal(boundary, known, 1) for known in times):
                times.append(boundary)
    for f in follow:
        for g in lead:
            (cf, af), (cg, ag) = f.speed_line(), g.speed_line()
            differ = af != ag
            safe_denominator = ca.if_else(differ, af - ag, 1)
            times.append(ca.if_else(differ, (cg - cf) / safe_denominator, 0))
    return [ca.fmax(t, 0) for t in times]


def derive_pair_distance(
    v_follow: ca.SX,
    v_lead: ca.SX,
    t_react: ca.SX,
    a_react: ca.SX,
    b_follow: ca.SX,
    b_lead: ca.SX,
    eps_v: ca.SX,
    eps_d: ca.SX,
) -> ca.SX:
    """The smallest measured gap that is safe under every admissible disturbance.

    The candidate at t = 0 gives ``D = 0``, so the result is never below ``eps_d``: the
    clipping at zero of the RSS formula falls out of the maximum instead of being added.
    """
    v_f = ca.fmax(v_follow + eps_v, 0)
    v_l = ca.fmax(v_lead - eps_v, 0)
    follow = follower_phases(v_f, t_react, a_react, b_follow)
    lead = leader_phases(v_l, b_lead)
    gains = [position(follow, t) - position(lead, t) for t in candidate_times(follow, lead)]
    return functools.reduce(ca.fmax, gains) + eps_d


@functools.cache
def pair_function() -> ca.Function:
    """The derived pair distance as a CasADi Function of :data:`PAIR_INPUTS` (all symbolic)."""
    symbols = [ca.SX.sym(name) for name in PAIR_INPUTS]
    return ca.Function("safe_pair_distance", symbols, [derive_pair_distance(*symbols)], list(PAIR_INPUTS), ["d_safe"])
