"""An agent waiting on an FMU that hangs learns which FMU it is.

Before: under ``pomsrl cosim serve`` a hanging FMU is killed at ``--step-timeout`` (10 s by
default), but the agent gave up at its reply timeout (2 s) with only ``no reply (the cosim's
signals) within 2 s``. Now the supervisor reports (BUSY) every 0.5 s which instance has been in
an FMI call for how long; the agent keeps waiting while such reports come, and raises with the
supervisor's report that names the instance once the step limit kills the FMU. Real processes:
a monitor, a cosim of the default scenario plus a Faulty FMU whose third doStep never returns,
and the agent, with a step limit (4 s) above the agent's reply timeout (2 s).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import new_run, start_cosim

from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.transport import launch
from pomsrl.transport.errors import CosimUnavailable

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "cosim"))
from faulty_fmu import faulty_fmu

STEP_TIMEOUT_S = 4.0
REPLY_TIMEOUT_S = 2.0


def test_the_agent_waits_for_a_slow_fmu_and_names_the_one_that_hangs(monitor, tmp_path):
    scenario = tmp_path / "hanging.toml"
    scenario.write_text(
        DEFAULT_SCENARIO.read_text()
        + f'\n[instances.bad]\nfmu = "{faulty_fmu(tmp_path)}"\nparameters = {{ fault = 1, at_step = 3 }}\n'
    )
    run = new_run()
    extra = (str(scenario), "--step-timeout", str(STEP_TIMEOUT_S))
    cosim = start_cosim(run, (monitor.endpoint,), extra=extra)
    env = CarFollowingEnv(
        scenario=str(scenario),
        zenoh={"run": run, "connect": [monitor.endpoint, cosim.endpoint], "reply_timeout_s": REPLY_TIMEOUT_S},
    )
    try:
        env.reset(seed=1)
        env.step(np.zeros(2, dtype=np.float32))
        env.step(np.zeros(2, dtype=np.float32))
        asked = time.monotonic()
        with pytest.raises(CosimUnavailable) as caught:
            env.step(np.zeros(2, dtype=np.float32))  # the third doStep of 'bad' never returns
        waited = time.monotonic() - asked
    finally:
        env.close()
        launch.stop(cosim)
    text = str(caught.value)
    print(
        f"the agent waited {waited:.1f} s (reply timeout {REPLY_TIMEOUT_S:g} s, "
        f"step limit {STEP_TIMEOUT_S:g} s): {text}"
    )
    assert "instance 'bad' (Faulty.fmu)" in text, text
    assert f"--step-timeout {STEP_TIMEOUT_S:g} s" in text
    assert STEP_TIMEOUT_S <= waited < STEP_TIMEOUT_S + REPLY_TIMEOUT_S + 1.0
