"""Running a system in libcosim (an independent FMI master, through libcosimpy) for comparisons.

libcosim steps every FMU in parallel from the values at the start of the step (Jacobi order)
and moves values between FMUs only at communication points; its time is integer nanoseconds.
These helpers record chosen variables after every step, so a test can put libcosim's
trajectory next to pomsrl's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

NANOSECONDS = 1_000_000_000


def quiet() -> None:
    """Only libcosim's errors on stderr (its default level prints every FMI call)."""
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)


def record(execution, variables: Sequence[str], steps: int) -> dict[str, np.ndarray]:
    """Step ``execution`` ``steps`` times; the values of ``instance.variable`` after each step."""
    from libcosimpy.CosimObserver import CosimObserver

    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    references: dict[str, tuple[int, int]] = {}
    for name in variables:
        instance, _, variable = name.partition(".")
        slave = index[instance]
        found = [v.reference for v in execution.slave_variables(slave) if v.name.decode() == variable]
        if not found:
            raise KeyError(f"libcosim: {instance} has no variable {variable}")
        references[name] = (slave, found[0])
    rows = np.empty((steps, len(variables)))
    for k in range(steps):
        if not execution.step():
            raise RuntimeError(f"libcosim failed at step {k}")
        for column, name in enumerate(variables):
            slave, reference = references[name]
            rows[k, column] = observer.last_real_values(slave, [reference])[0]
    return {name: rows[:, column] for column, name in enumerate(variables)}


def build_execution(
    dt: float,
    fmus: Mapping[str, str],
    start_values: Mapping[str, Mapping[str, float]],
    connections: Sequence[tuple[str, str]],
):
    """A libcosim execution of ``fmus`` (instance -> path) wired by ``(output, input)`` pairs."""
    from libcosimpy import CosimConstants
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    execution = CosimExecution.from_step_size(step_size=int(round(dt * NANOSECONDS)))
    slaves = {}
    for name, path in fmus.items():
        slaves[name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=name))

    def describe(instance: str, variable: str):
        found = [v for v in execution.slave_variables(slaves[instance]) if v.name.decode() == variable]
        if not found:
            raise KeyError(f"libcosim: {instance} has no variable {variable}")
        return found[0]

    for instance, values in start_values.items():
        for variable, value in values.items():
            description = describe(instance, variable)
            if description.type == CosimVariableType.INTEGER.value:
                ok = execution.integer_initial_value(slaves[instance], description.reference, int(value))
            else:
                ok = execution.real_initial_value(slaves[instance], description.reference, float(value))
            if not ok:
                raise RuntimeError(f"libcosim refused the start value {instance}.{variable} = {value!r}")
    for output, input_ in connections:
        (source, out), (target, in_) = output.split("."), input_.split(".")
        status = execution.connect_real_variables(
            slaves[source], describe(source, out).reference, slaves[target], describe(target, in_).reference
        )
        if status != CosimConstants.success:
            raise RuntimeError(f"libcosim refused the connection {output} -> {input_}")
    return execution
