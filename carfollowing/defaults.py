"""What the case study ships: its safety specification, its scenario and its training configs.

The files are package data, so they are found the same way in a checkout and in an installed
wheel. Commands take either a path or the name of a shipped file (``car_following``).
"""

from __future__ import annotations

from pathlib import Path

from pomsrl.carfollowing.errors import CarFollowingError

PAPER_SPEC = "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe))"
"""The paper's formula 16 with its bounds made explicit (DESIGN.md): safe distances only."""

ROAD_SPEED_LIMIT = 15.0
"""v_max of the road (m/s), the paper's value for all vehicles (Sec. 4.3): the reward's target
speed and the IDM baseline's desired speed."""

LANE_MARGIN = 0.85
"""Largest |lateral offset| (m) at which the ego, 1.8 m wide, is still inside its 3.5 m lane."""

DEFAULT_SPEC = (
    "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe)"
    f" and (lat_offset < {LANE_MARGIN}) and (lat_offset > -{LANE_MARGIN}))"
)
"""Formula 16 plus a lane clause: the ego stays inside its lane (:data:`LANE_MARGIN`).

Without it the robustness stays positive while a car steers off the road, so shaping and the
monitor say nothing about the commonest crash of an untrained policy."""

SPECS = {"default": DEFAULT_SPEC, "paper": PAPER_SPEC}
"""Specifications by the name an environment config may give instead of a formula."""

_HERE = Path(__file__).resolve().parent
SCENARIOS_DIR = _HERE / "scenarios"
CONFIGS_DIR = _HERE / "configs"
POLICIES_DIR = _HERE / "policies"
"""Trained policies shipped with the package, one run folder each (config.toml + best.pt)."""
DEFAULT_SCENARIO = SCENARIOS_DIR / "car_following.toml"
"""The paper's case study: ego between a front car that brakes hard and an IDM rear car."""


def shipped(folder: Path) -> dict[str, Path]:
    """The TOML files of a shipped folder by name (file name without ``.toml``)."""
    return {path.stem: path for path in sorted(folder.glob("*.toml"))}


def find_file(name_or_path: str | Path, folder: Path, kind: str) -> Path:
    """A path as given if it exists, else the shipped file of that name; refused naming both."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path.resolve()
    files = shipped(folder)
    if str(name_or_path) in files:
        return files[str(name_or_path)]
    raise CarFollowingError(
        f"{kind} {str(name_or_path)!r}: no such file (looked for {path.resolve()}) and no shipped {kind} of "
        f"that name (shipped: {', '.join(files) or 'none'})"
    )


def spec_text(name_or_formula: str) -> str:
    """The formula of a named spec (:data:`SPECS`), or the text itself if it is a formula."""
    return SPECS.get(name_or_formula, name_or_formula)


def scenario_file(name_or_path: str | Path) -> Path:
    """A scenario path, or the path of a shipped scenario by name (e.g. ``car_following``)."""
    return find_file(name_or_path, SCENARIOS_DIR, "scenario")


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
    return find_file(name_or_path, CONFIGS_DIR, "training config")
