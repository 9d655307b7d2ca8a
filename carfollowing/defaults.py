"""What the case study ships: its safety specification, its scenario and its training configs.

The files are package data, so they are found the same way in a checkout and in an installed
wheel. Commands take either a path or the name of a shipped file (``car_following``).
"""

from __future__ import annotations

from pathlib import Path

from pomsrl.carfollowing.errors import CarFollowingError

DEFAULT_SPEC = "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe))"
"""The paper's formula 16 with its bounds made explicit (DESIGN.md)."""

_HERE = Path(__file__).resolve().parent
SCENARIOS_DIR = _HERE / "scenarios"
CONFIGS_DIR = _HERE / "configs"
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


def scenario_file(name_or_path: str | Path) -> Path:
    """A scenario path, or the path of a shipped scenario by name (e.g. ``car_following``)."""
    return find_file(name_or_path, SCENARIOS_DIR, "scenario")


def config_file(name_or_path: str | Path) -> Path:
    """A training config path, or the path of a shipped config by name (e.g. ``quickstart``)."""
    return find_file(name_or_path, CONFIGS_DIR, "training config")
