"""pyproject.toml declares what the wheel holds, so that installing it is silent and complete."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _setuptools() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def _folder(package: str, package_dir: dict[str, str]) -> Path:
    """The source folder of ``package`` under the package-dir mapping (the longest mapped prefix)."""
    parts = package.split(".")
    base = max((p for p in package_dir if parts[: len(p.split("."))] == p.split(".")), key=len)
    return REPO / package_dir[base] / Path(*parts[len(base.split(".")) :])


def test_every_folder_holding_package_data_is_a_declared_package() -> None:
    """setuptools warns "Package would be ignored" for every importable folder under a package
    that holds package data but is not in ``packages`` (and a later setuptools drops its files)."""
    tool = _setuptools()
    declared = set(tool["packages"])
    undeclared = set()
    for package, patterns in tool["package-data"].items():
        folder = _folder(package, tool["package-dir"])
        files = [path for pattern in patterns for path in folder.glob(pattern) if path.is_file()]
        assert files, f"package-data of {package}: {patterns} match no file in {folder}"
        for path in files:
            name = package
            for part in path.relative_to(folder).parts[:-1]:
                if not part.isidentifier():  # not importable: setuptools treats it as data of the package above
                    break
                name = f"{name}.{part}"
                if name not in declared:
                    undeclared.add(name)
    assert not undeclared, f"add {sorted(undeclared)} to [tool.setuptools] packages in pyproject.toml"
