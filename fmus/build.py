"""Build our FMUs from the model sources next to this module: generate, compile, zip.

Each model folder ``<Model>/`` of this package holds ``model.toml`` (variables) and
``model.c`` (equations); ``framework/`` is the shared FMI layer. For every model this writes
``<out>/<Model>.fmu`` (FMI 2.0 CS, ``binaries/linux64``) and, when the model sets
``fmi3 = true``, ``<out>/fmi3/<Model>.fmu`` (FMI 3.0 CS, ``binaries/x86_64-linux``). The
default ``<out>`` is :func:`pomsrl.paths.fmu_dir`, where scenarios find them as
``pomsrl:<Model>.fmu``.

Incremental: the GUID / instantiationToken is derived from a hash of everything that goes
into the binary (model files, framework, these builder modules, compiler flags, FMI
version), so an existing ``.fmu`` whose token matches is up to date and is not rebuilt. The
same token is compiled into the binary, which refuses to instantiate with any other one.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from pomsrl.fmi import PLATFORM_FOLDERS
from pomsrl.fmus import codegen, description, model_spec
from pomsrl.fmus.errors import FMUBuildError
from pomsrl.fmus.model_spec import ModelSpec
from pomsrl.paths import builtin_fmu_path, fmu_dir

logger = logging.getLogger(__name__)

SOURCE_DIR = Path(__file__).resolve().parent
"""The model folders and ``framework/`` (package data of ``pomsrl.fmus``)."""
# -ffp-contract=off: no fused multiply-add, so C arithmetic rounds like numpy (the monitor FMU must
# equal the monitor's offline evaluation float for float).
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-Wall", "-Werror", "-fvisibility=hidden", "-ffp-contract=off")
_BUILDER_MODULES = (Path(__file__), Path(model_spec.__file__), Path(codegen.__file__), Path(description.__file__))
_COMPILER_LOCATION = re.compile(r"^([^\s:][^:]*):\d+(?::\d+)?: (?:fatal )?error", re.MULTILINE)


@dataclass(frozen=True)
class BuildResult:
    """One produced FMU: ``status`` is ``"built"`` or ``"up-to-date"``."""

    name: str
    path: Path
    status: str
    fmi_version: int = 2


def fmu_path(name: str, fmi_version: int = 2) -> Path:
    """Path of one of our built FMUs in the default folder (FMI 3 builds live in ``fmi3/``)."""
    if fmi_version not in PLATFORM_FOLDERS:
        raise FMUBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    return builtin_fmu_path(name, fmi_version)


def fmi_headers_dir() -> Path:
    """The FMI 2/3 C headers that fmpy ships (``<fmpy>/c-code``)."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def find_models(src_dir: Path) -> list[Path]:
    """Every ``<src>/<Model>/model.toml``, sorted by model name."""
    if not src_dir.is_dir():
        raise FMUBuildError(f"{src_dir}: FMU source folder does not exist (expected fmus/ with one folder per model)")
    models = sorted(p for p in src_dir.glob("*/model.toml") if p.parent.name != "framework")
    if not models:
        raise FMUBuildError(f"{src_dir}: no model folders (a model is <folder>/model.toml + model.c)")
    return models


def _compiler() -> str:
    """The C compiler command: ``$CC`` (may carry flags, e.g. ``"gcc -m64"``) or ``cc``."""
    return os.environ.get("CC", "cc")


def _input_files(spec: ModelSpec, framework_dir: Path) -> list[Path]:
    model_files = sorted(p for p in spec.folder.iterdir() if p.suffix in {".toml", ".c", ".h"})
    framework_files = sorted(p for p in framework_dir.iterdir() if p.suffix in {".c", ".h"})
    return model_files + framework_files + list(_BUILDER_MODULES)


def instantiation_token(spec: ModelSpec, framework_dir: Path, fmi_version: int) -> str:
    """A GUID-shaped hash of every input of the build (sources, builder, flags, version)."""
    digest = hashlib.sha256()
    digest.update(f"fmi{fmi_version} {_compiler()} {' '.join(CFLAGS)}\n".encode())
    for path in _input_files(spec, framework_dir):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return "{" + str(uuid.UUID(hex=digest.hexdigest()[:32])) + "}"


def _token_in(fmu: Path) -> str | None:
    """The GUID/instantiationToken of an existing .fmu, or None if it is missing or unreadable."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None
    return root.get("guid") or root.get("instantiationToken")


def _compile(spec: ModelSpec, framework_dir: Path, fmi_version: int, token: str, work: Path) -> Path:
    model_c = spec.folder / "model.c"
    if not model_c.is_file():
        raise FMUBuildError(f"{model_c}: missing; each model folder needs model.c with its equations")
    (work / "model_vars.h").write_text(codegen.model_header(spec, token))
    (work / "model_vars.c").write_text(codegen.model_table(spec))
    binary = work / f"{spec.name}.so"
    command = [
        *shlex.split(_compiler()),
        *CFLAGS,
        "-I",
        str(work),
        "-I",
        str(framework_dir),
        "-I",
        str(fmi_headers_dir()),
        str(framework_dir / "fw_core.c"),
        str(framework_dir / f"fmi{fmi_version}.c"),
        str(work / "model_vars.c"),
        str(model_c),
        "-o",
        str(binary),
        "-lm",
    ]
    try:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
    except FileNotFoundError as error:
        raise FMUBuildError(f"C compiler {_compiler()!r} not found: install gcc/clang or set CC") from error
    if result.returncode != 0:
        located = _COMPILER_LOCATION.search(result.stderr)
        culprit = located.group(1) if located else str(model_c)
        raise FMUBuildError(
            f"{culprit}: compiling {spec.name} (FMI {fmi_version}) failed "
            f"({_compiler()} exit status {result.returncode}):\n{result.stderr.strip()}"
        )
    return binary


def _zip(spec: ModelSpec, fmi_version: int, token: str, binary: Path, target: Path) -> None:
    xml = (
        description.fmi2_model_description(spec, token)
        if fmi_version == 2
        else description.fmi3_model_description(spec, token)
    )
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
    with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("modelDescription.xml", xml)
        archive.write(binary, f"binaries/{PLATFORM_FOLDERS[fmi_version]}/{spec.name}.so")
    os.replace(partial, target)  # atomic: a concurrent reader never sees half an FMU


def build_model(
    spec: ModelSpec, framework_dir: Path, fmi_version: int, target: Path, force: bool = False
) -> BuildResult:
    """Build one FMU unless an up-to-date one (same token) is already at ``target``."""
    token = instantiation_token(spec, framework_dir, fmi_version)
    if not force and _token_in(target) == token:
        return BuildResult(spec.name, target, "up-to-date", fmi_version)
    work = Path(tempfile.mkdtemp(prefix=f"pomsrl-fmu-{spec.name}-"))
    try:
        binary = _compile(spec, framework_dir, fmi_version, token, work)
        _zip(spec, fmi_version, token, binary, target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    logger.info("built %s (FMI %d) -> %s", spec.name, fmi_version, target)
    return BuildResult(spec.name, target, "built", fmi_version)


def build_folder(
    model_dir: Path, target: Path, fmi_versions: Iterable[int] = (2, 3), force: bool = False
) -> list[BuildResult]:
    """Build a model folder from anywhere (e.g. generated) on this package's framework.

    ``target`` is the FMI 2 file; the FMI 3 build goes to ``fmi3/<name>`` beside it, as for our
    own FMUs (``pomsrl:fmi3/Vehicle.fmu``). Incremental like :func:`build_all`: a target whose
    token matches the sources is left as it is.
    """
    spec = model_spec.load_model_spec(Path(model_dir) / "model.toml")
    target = Path(target)
    results = []
    for version in fmi_versions:
        if version not in PLATFORM_FOLDERS:
            raise FMUBuildError(f"fmi_versions must hold 2 and/or 3, got {version!r}")
        path = target if version == 2 else target.parent / "fmi3" / target.name
        results.append(build_model(spec, SOURCE_DIR / "framework", version, path, force))
    return results


def build_all(src_dir: Path | None = None, out_dir: Path | None = None, force: bool = False) -> list[BuildResult]:
    """Build every model under ``src_dir`` (default: this package's models) into ``out_dir``.

    ``out_dir`` defaults to :func:`pomsrl.paths.fmu_dir`. Returns one result per FMU: FMI 2
    builds first (by model name), then FMI 3 builds. Raises
    :class:`~pomsrl.fmus.errors.FMUBuildError` naming the file at fault.
    """
    src_dir = Path(src_dir) if src_dir is not None else SOURCE_DIR
    out_dir = Path(out_dir) if out_dir is not None else fmu_dir()
    models = find_models(src_dir)
    framework_dir = src_dir / "framework"
    if not (framework_dir / "fw.h").is_file():
        raise FMUBuildError(f"{framework_dir}: the shared FMI framework (fw.h, fw_core.c, fmi2.c, fmi3.c) is missing")
    specs = [model_spec.load_model_spec(path) for path in models]
    jobs = [(spec, 2, out_dir / f"{spec.name}.fmu") for spec in specs]
    jobs += [(spec, 3, out_dir / "fmi3" / f"{spec.name}.fmu") for spec in specs if spec.fmi3]
    with ThreadPoolExecutor(max_workers=2) as pool:  # compilers run as processes; 2 cores here
        futures = [
            pool.submit(build_model, spec, framework_dir, version, target, force) for spec, version, target in jobs
        ]
        return [future.result() for future in futures]


def ensure_built(fmus: Iterable[Path]) -> list[BuildResult]:
    """Bring pomsrl's own FMUs up to date if any of ``fmus`` is one of them; others are left alone.

    Called before a scenario is opened, so that a fresh install (or an upgrade that changed a
    model) never runs a missing or stale FMU. Up-to-date FMUs cost a hash of their sources.
    """
    own = fmu_dir().resolve()
    if not any(own in Path(path).resolve().parents for path in fmus):
        return []
    return build_all()
