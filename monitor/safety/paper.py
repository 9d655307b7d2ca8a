"""The source paper's printed safe distances, kept verbatim so its experiments can be rerun.

Printed (paper, formula 16, one braking limit ``a_max`` for every car)::

    d_f_safe = v_eps*t_react + v_e^2/(2*a_max) - v_f^2/(2*a_max)
    d_b_safe = (v_max^2 - v_b^2)/(2*a_max) - (v_eps*t_react + (v_max^2 - v^2)/(2*a_max))

``v_eps`` is the ego speed under the disturbance, taken at its worst case ``v + eps_v``;
``v_e`` and ``v`` are the ego's measured speed, ``v_f`` and ``v_b`` those of the front and
rear car. Nothing is corrected here (no clipping, no disturbance on the other cars or on
distances): ``docs/safe_distances.md`` says where these deviate from the derivation.
"""

from __future__ import annotations

import casadi as ca


def paper_front(v: ca.SX, v_f: ca.SX, t_react: float, a_max: float, eps_v: float | ca.SX) -> ca.SX:
    """The paper's ``d_f_safe`` exactly as printed."""
    v_eps = v + eps_v
    return v_eps * t_react + v**2 / (2 * a_max) - v_f**2 / (2 * a_max)


def paper_rear(v_b: ca.SX, v: ca.SX, t_react: float, a_max: float, eps_v: float | ca.SX, v_max: float) -> ca.SX:
    """The paper's ``d_b_safe`` exactly as printed."""
    v_eps = v + eps_v
    return (v_max**2 - v_b**2) / (2 * a_max) - (v_eps * t_react + (v_max**2 - v**2) / (2 * a_max))
