"""Hand-derived closed forms of the pair distance, in numpy: the oracle for the derivation.

Written independently of :mod:`monitor.safety.kinematics` (a case analysis instead of a
candidate enumeration) so that agreement of the two is evidence, not a tautology.

With ``u`` and ``w`` the worst-case true speeds of follower and leader (see the
derivation), ``rho = t_react``, ``a = a_react``, ``u1 = u + a*rho`` the follower's speed
when it starts braking, and ``w1 = max(w - b_lead*rho, 0)`` the leader's speed then:

* RSS (Shalev-Shwartz et al. 2017, Def. 1), valid when ``b_follow <= b_lead``::

      d = [u*rho + a*rho^2/2 + u1^2/(2*b_follow) - w^2/(2*b_lead)]_+

  The relative speed never turns negative after the reaction while both move, so the
  follower gains distance until it stops and the closest approach is at rest.
* ``b_follow > b_lead``: the relative speed ``u1 - w1`` at the end of the reaction falls
  at ``b_follow - b_lead``. If it is <= 0 the follower never gains (d = 0). If it reaches
  zero at ``s = rho + (u1 - w1)/(b_follow - b_lead)`` while the leader still moves
  (``s <= w/b_lead``), the closest approach is at ``s`` (or at the start, if the follower
  first fell back during the reaction)::

      d = [D(rho) + (u1 - w1)^2 / (2*(b_follow - b_lead))]_+,
      D(rho) = u*rho + a*rho^2/2 - (w*rho - b_lead*rho^2/2)

  otherwise the leader stops first and the follower gains until it stops: the RSS value.

The measured gap must exceed ``d`` by ``eps_d`` in every case.
"""

from __future__ import annotations

import numpy as np

Values = float | np.ndarray
"""A number or an array of them; arrays broadcast together."""


def _worst_speeds(v_follow: Values, v_lead: Values, eps_v: Values) -> tuple[np.ndarray, np.ndarray]:
    return np.maximum(np.add(v_follow, eps_v), 0.0), np.maximum(np.subtract(v_lead, eps_v), 0.0)


def rss_distance(
    v_follow: Values,
    v_lead: Values,
    t_react: Values,
    a_react: Values,
    b_follow: Values,
    b_lead: Values,
    eps_v: Values,
    eps_d: Values,
) -> np.ndarray:
    """The RSS minimum distance (at rest) with the disturbance's worst case; arrays broadcast."""
    u, w = _worst_speeds(v_follow, v_lead, eps_v)
    u1 = u + a_react * t_react
    at_rest = u * t_react + a_react * t_react**2 / 2 + u1**2 / (2 * b_follow) - w**2 / (2 * b_lead)
    return np.maximum(at_rest, 0.0) + eps_d


def closed_form_distance(
    v_follow: Values,
    v_lead: Values,
    t_react: Values,
    a_react: Values,
    b_follow: Values,
    b_lead: Values,
    eps_v: Values,
    eps_d: Values,
) -> np.ndarray:
    """The minimum-over-the-manoeuvre distance by the case analysis above; arrays broadcast."""
    v_follow, v_lead, t_react, a_react, b_follow, b_lead, eps_v, eps_d = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (v_follow, v_lead, t_react, a_react, b_follow, b_lead, eps_v, eps_d))
    )
    u, w = _worst_speeds(v_follow, v_lead, eps_v)
    rss = rss_distance(v_follow, v_lead, t_react, a_react, b_follow, b_lead, eps_v, eps_d)
    u1 = u + a_react * t_react
    w1 = np.maximum(w - b_lead * t_react, 0.0)
    closing = u1 - w1
    harder = b_follow > b_lead
    excess = np.where(harder, b_follow - b_lead, 1.0)
    s = t_react + closing / excess
    before_leader_stops = s <= w / b_lead
    gain_at_reaction_end = u * t_react + a_react * t_react**2 / 2 - (w * t_react - b_lead * t_react**2 / 2)
    early = np.maximum(gain_at_reaction_end + closing**2 / (2 * excess), 0.0) + eps_d
    harder_value = np.where(closing <= 0, eps_d, np.where(before_leader_stops, early, rss))
    return np.where(harder, harder_value, rss)
