"""Fixtures for the FMU tests: build once per session (incremental), drive FMUs through fmpy."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import defaultCallbacks as fmi2_default_callbacks

from pomsrl.fmus.build import BuildResult, build_all


@pytest.fixture(scope="session")
def built() -> dict[tuple[str, int], BuildResult]:
    """All our FMUs in build/fmus (rebuilt only if a source changed), keyed by (name, FMI version)."""
    return {(r.name, r.fmi_version): r for r in build_all()}


class Fmu:
    """One FMU instance driven the way a co-simulation master does: set inputs, doStep, get.

    Collects every message the FMU logs in ``messages`` as (status, text).
    """

    def __init__(self, path: Path, unzip_dir: str, name: str = "test", guid: str | None = None) -> None:
        md = read_model_description(path)
        self.version = md.fmiMajorVersion
        self.variables = {v.name: v for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        kwargs = dict(
            guid=guid or md.guid or md.instantiationToken,
            unzipDirectory=unzip_dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        if self.version == 2:
            self.fmu = FMU2Slave(**kwargs)
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(
                lambda env, inst, status, cat, msg: self.messages.append((status, msg.decode()))
            )
            self._callbacks.allocateMemory = fmi2_default_callbacks.allocateMemory
            self._callbacks.freeMemory = fmi2_default_callbacks.freeMemory
            self.fmu.instantiate(callbacks=self._callbacks)
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(logMessage=lambda env, status, cat, msg: self.messages.append((status, msg.decode())))
        self.time = 0.0

    def _vr(self, name: str) -> int:
        return self.variables[name].valueReference

    def set(self, **values: float) -> None:
        for name, value in values.items():
            integer = self.variables[name].type in ("Integer", "Int32")
            if self.version == 2:
                (self.fmu.setInteger if integer else self.fmu.setReal)([self._vr(name)], [value])
            else:
                (self.fmu.setInt32 if integer else self.fmu.setFloat64)([self._vr(name)], [value])

    def get(self, *names: str) -> list[float]:
        vrs = [self._vr(n) for n in names]
        return list(self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs))

    def initialize(self, **values: float) -> None:
        self.set(**values)
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        self.fmu.exitInitializationMode()
        self.time = 0.0

    def step(self, dt: float) -> None:
        self.fmu.doStep(self.time, dt)
        self.time += dt

    def run(self, dt: float, n: int, outputs: tuple[str, ...], **inputs: float) -> np.ndarray:
        """n steps with constant inputs; rows are [time, *outputs] including the initial row."""
        self.set(**inputs)
        rows = [[self.time, *self.get(*outputs)]]
        for _ in range(n):
            self.step(dt)
            rows.append([self.time, *self.get(*outputs)])
        return np.array(rows)

    def reset(self) -> None:
        self.fmu.reset()
        self.time = 0.0

    def close(self) -> None:
        self.fmu.freeInstance()


@pytest.fixture(scope="session")
def _unzipped(
    built: dict[tuple[str, int], BuildResult], tmp_path_factory: pytest.TempPathFactory
) -> dict[tuple[str, int], str]:
    root = tmp_path_factory.mktemp("unzipped")
    return {key: extract(str(r.path), unzipdir=str(root / f"{key[0]}-fmi{key[1]}")) for key, r in built.items()}


@pytest.fixture
def open_fmu(
    built: dict[tuple[str, int], BuildResult], _unzipped: dict[tuple[str, int], str]
) -> Iterator[Callable[..., Fmu]]:
    """Factory ``open_fmu(name, fmi_version=2, guid=None) -> Fmu``; instances are freed afterwards."""
    opened: list[Fmu] = []

    def factory(name: str, fmi_version: int = 2, guid: str | None = None) -> Fmu:
        fmu = Fmu(built[(name, fmi_version)].path, _unzipped[(name, fmi_version)], guid=guid)
        opened.append(fmu)
        return fmu

    yield factory
    for fmu in opened:
        fmu.close()
