"""pomsrl's FMU logger no longer leaves fmpy's process-wide proxy dangling.

fmpy formats FMI 2 log messages in a native proxy that forwards to the *last* Python logger
registered. pomsrl used to register one per instance and free it with the instance, so after a
pomsrl run any FMU logging through fmpy's default callbacks called freed memory and Python
crashed. The check runs in a fresh interpreter, where the crash is an exit by SIGSEGV.
"""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import gc, logging
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.paths import builtin_fmu_path

logging.basicConfig(level=logging.DEBUG)
for _ in range(3):  # pomsrl's instances come and go
    with CoSimulation(load_scenario(scenario_file("car_following"))) as sim:
        sim.reset(1, {"ego.v0": 12.0})
        sim.step([0.0, 0.0])
del sim
gc.collect()
path = str(builtin_fmu_path("Vehicle"))
md = read_model_description(path)
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="Vehicle", instanceName="plain")
slave.instantiate(loggingOn=True)  # fmpy's default callbacks: its own printLogMessage
slave.setReal([v.valueReference for v in md.modelVariables if v.name == "wheelbase"], [-1.0])
slave.setupExperiment(startTime=0.0)
try:
    slave.enterInitializationMode()
    slave.exitInitializationMode()  # refused: the FMU logs why
except Exception as error:
    print("refused:", error)
print("alive")
"""


def test_an_fmu_logging_through_fmpys_defaults_after_pomsrl_does_not_crash():
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, (result.returncode, result.stderr[-3000:])
    assert "alive" in result.stdout
    # fmpy's own logger printed the FMU's message (not pomsrl's logging)
    assert "wheelbase" in result.stdout, result.stdout[-2000:]
