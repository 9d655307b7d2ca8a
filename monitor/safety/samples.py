"""Where the verification evaluates the pair formula: random points and switching surfaces.

The derived formula is a maximum over candidate times with clipping; an error in it would
show up first where the active case changes, so besides uniform samples of the whole input
box, points are placed exactly on each surface where a case switches (and 1e-9 beside it).
"""

from __future__ import annotations

import numpy as np

# Sampling box of the pair inputs for the random checks (see PAIR_INPUTS).
SAMPLE_BOX: dict[str, tuple[float, float]] = {
    "v_follow": (0.0, 45.0),
    "v_lead": (0.0, 45.0),
    "t_react": (0.01, 2.0),
    "a_react": (0.0, 4.0),
    "b_follow": (1.0, 10.0),
    "b_lead": (1.0, 10.0),
    "eps_v": (0.0, 2.0),
    "eps_d": (0.0, 2.0),
}


def random_samples(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Uniform samples of the pair inputs over :data:`SAMPLE_BOX`."""
    return {k: rng.uniform(lo, hi, n) for k, (lo, hi) in SAMPLE_BOX.items()}


def boundary_samples(n: int, rng: np.random.Generator) -> dict[str, dict[str, np.ndarray]]:
    """Samples placed on each switching surface of the piecewise formula (and 1e-9 around it).

    Each surface is reached by solving for one speed given the others; ``u``/``w`` are the
    worst-case true speeds, from which the measured ones are recovered via ``eps_v``.
    """
    surfaces: dict[str, dict[str, np.ndarray]] = {}

    def place(
        base: dict[str, np.ndarray], u: np.ndarray | None = None, w: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        s = dict(base)
        if u is not None:
            s["v_follow"] = u - s["eps_v"]
        if w is not None:
            s["v_lead"] = w + s["eps_v"]
        return s

    def base() -> dict[str, np.ndarray]:
        return random_samples(n, rng)

    b = base()
    surfaces["leader stops at end of reaction"] = place(b, w=b["b_lead"] * b["t_react"])
    b = base()
    w1 = np.maximum(b["v_lead"] - b["eps_v"] - b["b_lead"] * b["t_react"], 0)
    surfaces["equal speeds at end of reaction"] = place(b, u=np.maximum(w1 - b["a_react"] * b["t_react"], 0.0))
    b = base()
    b["b_follow"] = b["b_lead"] * rng.uniform(1.05, 2.5, n)
    w = b["v_lead"] - b["eps_v"]
    w = np.maximum(w, b["b_lead"] * b["t_react"])  # leader still moving at the end of reaction
    # closest approach exactly when the leader stops: u1 = w*b_follow/b_lead - b_follow*rho
    u1 = w * b["b_follow"] / b["b_lead"] - b["b_follow"] * b["t_react"]
    u = u1 - b["a_react"] * b["t_react"]
    ok = u >= 0
    surfaces["closest approach when the leader stops"] = {k: v[ok] for k, v in place(b, u=u, w=w).items()}
    b = base()
    b["b_follow"] = b["b_lead"].copy()
    surfaces["equal braking (b_follow = b_lead)"] = b
    b = base()
    b["b_follow"] = b["b_lead"] * (1 + rng.choice([-1e-9, 1e-9], n))
    surfaces["nearly equal braking (1e-9)"] = b
    b = base()
    b["b_follow"] = np.minimum(b["b_follow"], b["b_lead"])
    u = b["v_follow"] + b["eps_v"]
    at_rest = (
        u * b["t_react"]
        + b["a_react"] * b["t_react"] ** 2 / 2
        + (u + b["a_react"] * b["t_react"]) ** 2 / (2 * b["b_follow"])
    )
    surfaces["RSS value exactly zero"] = place(b, w=np.sqrt(2 * b["b_lead"] * at_rest))
    b = base()
    surfaces["zero true speeds (eps clips)"] = place(b, u=np.zeros(n), w=np.zeros(n))
    b = base()
    surfaces["follower stops when the reaction ends"] = dict(b, a_react=np.zeros(n), v_follow=-b["eps_v"])
    nudged = {}
    for name, s in surfaces.items():
        for sign in (-1e-9, 1e-9):
            nudged[f"{name} {sign:+g}"] = dict(s, v_follow=s["v_follow"] + sign, v_lead=s["v_lead"] - sign)
    surfaces.update(nudged)
    return surfaces
