"""What the case study ships: its safety specification, its scenario and its training configs.

The files are package data, so they are found the same way in a checkout and in an installed
wheel. Commands take either a path or the name of a shipped file (``car_following``).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path

from pomsrl.carfollowing.errors import CarFollowingError
from pomsrl.paths import find_file, shipped

PAPER_SPEC = "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe))"
"""The paper's formula 16 with its bounds made explicit (DESIGN.md): safe distances only."""

ROAD_SPEED_LIMIT = 15.0
"""v_max of the road (m/s), the paper's value for all vehicles (Sec. 4.3): the reward's target
speed and the IDM baseline's desired speed."""

LANE_MARGIN = 0.85
"""Largest |lateral offset| (m) at which the ego, 1.8 m wide, is still inside its 3.5 m lane."""

UNSCALED_SPEC = (
    "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe)"
    f" and (lat_offset < {LANE_MARGIN}) and (lat_offset > -{LANE_MARGIN}))"
)
"""Formula 16 plus a lane clause (the ego stays inside its lane, :data:`LANE_MARGIN`), every
margin in metres: the default until the scales of :data:`DEFAULT_SPEC`.

Its robustness is the lane margin on every sample of the IDM episodes in docs/pstl.md: 0.85 m
at most, below both gap margins (medians 11 m and 10 m, smallest 1.58 m), so shaping and the
prioritised replay built on it see the lane offset only."""

GAP_SCALE = 15.0
"""Scale (m) of the gap clauses of :data:`DEFAULT_SPEC`: the safe distance at the road's
speed limit, ``d_f_safe = d_b_safe = t_react * v = 1 s * 15 m/s`` for cars at equal speeds
and equal braking limits (the default scenario's: 8 m/s2 each, t_react = 1 s)."""

DEFAULT_SPEC = (
    f"historically[0, 2](scale[{GAP_SCALE:g}](d_f > d_f_safe) and once[0, 2](scale[{GAP_SCALE:g}](d_b > d_b_safe))"
    f" and scale[{LANE_MARGIN}](lat_offset < {LANE_MARGIN}) and scale[{LANE_MARGIN}](lat_offset > -{LANE_MARGIN}))"
)
"""Formula 16 plus a lane clause, every atom's margin divided by a scale (docs/pstl.md, "Scaled
atoms"), so that rho is the clause closest to violation *relative to its own range* rather than
the one with the smallest number of metres. The lane clause is there because without it the
robustness stays positive while a car steers off the road, so shaping and the monitor would say
nothing about the commonest crash of an untrained policy. The same Boolean semantics, horizon
and signals as :data:`UNSCALED_SPEC`.

Why these scales: each makes 1 mean "a full, comfortable slack" and 0 the violation.

- Lane clauses, ``scale[0.85]``: :data:`LANE_MARGIN` is the whole slack a car can have, at the
  lane centre; scaled, the margin runs from 1 (centred) to 0 (a wheel on the line).
- Gap clauses, ``scale[15]`` (:data:`GAP_SCALE`): a gap has no largest slack, so the unit is the
  safe distance at cruise: a scaled margin of 1 is a gap of twice the safe distance at the speed
  limit, i.e. one more reaction time of travel in hand. Smaller scales (a few metres) would make
  every close-following sample outrank any lane excursion; the safe distance itself as the scale
  (a relative margin ``d_f / d_f_safe - 1``) is undefined at standstill, where it is 0.
"""

SPECS = {"default": DEFAULT_SPEC, "unscaled": UNSCALED_SPEC, "paper": PAPER_SPEC}
"""Specifications by the name a config or a command may give instead of a formula (:func:`resolve_spec`)."""

_HERE = Path(__file__).resolve().parent
SCENARIOS_DIR = _HERE / "scenarios"
CONFIGS_DIR = _HERE / "configs"
POLICIES_DIR = _HERE / "policies"
"""Trained policies shipped with the package, one run folder each (config.toml + best.pt)."""
DEFAULT_SCENARIO = SCENARIOS_DIR / "car_following.toml"
"""The paper's case study: ego between a front car that brakes hard and an IDM rear car."""


@dataclass(frozen=True)
class Spec:
    """A safety specification as a command or a config gives it: a :data:`SPECS` name or a formula."""

    text: str
    """The pSTL formula."""
    name: str | None = None
    """The :data:`SPECS` name it was given by; None for a formula given as text."""

    def safe_distance_variant(self, asked: str | None) -> str | None:
        """The variant of the case study's ``d_f_safe``/``d_b_safe`` a command adds for this spec.

        ``asked`` is what the command was told: a variant, ``"none"`` (add none) or None (not
        said). Not said, a named spec gets ``"derived"``, since every named spec reads both and
        would otherwise fail on its first sample; a formula given as text gets none.
        """
        if asked is not None:
            return None if asked == "none" else asked
        return "derived" if self.name is not None else None


def resolve_spec(name_or_formula: str) -> Spec:
    """The spec a command or config means: a name of :data:`SPECS`, else the text as a formula.

    Every place that takes a spec resolves it here, so ``--spec default`` means the same in
    every command. Text that is neither is refused with the parser's caret message plus the
    known names (and the close one), so a mistyped name is not reported only as bad syntax.
    """
    if name_or_formula in SPECS:
        return Spec(SPECS[name_or_formula], name_or_formula)
    from pomsrl.monitor import SpecError, parse

    try:
        parse(name_or_formula)
    except SpecError as error:
        names = ", ".join(SPECS)
        close = difflib.get_close_matches(name_or_formula.strip(), SPECS, n=1)
        if close:
            hint = f"did you mean the named spec {close[0]!r}? (named specs: {names})"
            hint += f"; as a formula: {error.hint}" if error.hint else ""
        else:
            hint = (f"{error.hint}; " if error.hint else "") + f"named specs are taken too: {names}"
        raise SpecError(error.message, error.text, error.start, error.end, hint) from None
    return Spec(name_or_formula)


def scenario_file(name_or_path: str | Path) -> Path:
    """A scenario path, or the path of a shipped scenario by name: the case study's (``car_following``,
    ``tailgater``, ...) or the engine's own (``cartpole``, :mod:`pomsrl.cosim.shipped`)."""
    from pomsrl.cosim.shipped import shipped_scenarios

    return find_file(name_or_path, {**shipped(SCENARIOS_DIR), **shipped_scenarios()}, "scenario", CarFollowingError)


def policy_folder(name_or_path: str | Path) -> Path:
    """A training run folder, or a shipped policy's folder by name (e.g. ``pom-sddpg``)."""
    path = Path(name_or_path).expanduser()
    if path.is_dir():
        return path
    shipped_policies = sorted(p.name for p in POLICIES_DIR.iterdir() if (p / "best.pt").is_file())
    if str(name_or_path) in shipped_policies:
        return POLICIES_DIR / str(name_or_path)
    raise CarFollowingError(
        f"policy {str(name_or_path)!r}: no such run folder (looked for {path.resolve()}) and no shipped policy of "
        f"that name (shipped: {', '.join(shipped_policies) or 'none'})"
    )


def config_file(name_or_path: str | Path) -> Path:
    """A training config path, or the path of a shipped config by name (e.g. ``quickstart``)."""
    return find_file(name_or_path, shipped(CONFIGS_DIR), "training config", CarFollowingError)
