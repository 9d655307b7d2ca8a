"""pomsrl's own FMUs and the builder that makes them.

Each model is a folder of this package (``Vehicle/``, ``FrontDriver/``, ...) holding
``model.toml`` (its variables, declared once) and ``model.c`` (its equations), on the shared
FMI 2.0 / 3.0 Co-Simulation framework in ``framework/``. :func:`build_all` generates, compiles
and zips them into :func:`pomsrl.paths.fmu_dir`, where scenarios find them as
``pomsrl:<Model>.fmu``. See docs/fmus.md.
"""

from pomsrl.fmus.build import BuildResult, build_all, build_folder, ensure_built, fmu_path
from pomsrl.fmus.errors import FMUBuildError

__all__ = ["BuildResult", "FMUBuildError", "build_all", "build_folder", "ensure_built", "fmu_path"]
