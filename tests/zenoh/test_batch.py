"""Several environments per message: the batch path gives each environment its in-process values."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import LIFETIME, loopback, new_run

from pomsrl.carfollowing.defaults import resolve_spec
from pomsrl.carfollowing.env import CarFollowingConfig
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.monitor import OnlineMonitor, parse
from pomsrl.tasks.remote import BatchRemote, RemoteConfig
from pomsrl.transport import launch, protocol
from pomsrl.transport.errors import ProtocolError, RemoteRefused

N = 6


def test_batch_messages_round_trip():
    status = np.array([0, 1, 3], dtype=np.uint8)
    signals = np.arange(12.0).reshape(3, 4)
    decoded = protocol.decode(protocol.encode(protocol.BatchStep(4, 0, status, signals, {"signals": list("abcd")})))
    assert np.array_equal(decoded.status, status) and np.array_equal(decoded.signals, signals)
    assert decoded.metadata == {"signals": ["a", "b", "c", "d"]}
    actions = protocol.decode(protocol.encode(protocol.BatchAction(4, 7, np.ones((3, 2)) / 3))).actions
    assert np.array_equal(actions, np.ones((3, 2)) / 3)
    assert protocol.decode(protocol.encode(protocol.BatchReset(4, (1, -2, 3)))).seeds == (1, -2, 3)
    with pytest.raises(ProtocolError, match=r"BATCH_ACTION message, byte 16: truncated: actions \(3 x 2 <f8\)"):
        protocol.decode(protocol.encode(protocol.BatchAction(4, 7, np.ones((3, 2))))[:-1])


def test_every_environment_of_a_batch_matches_its_in_process_twin(monitor):
    config = CarFollowingConfig()
    run = new_run()
    cosim = launch.start(
        "cosim",
        ["cosim", "serve", "--run", run, "--envs", str(N), "--lifetime", LIFETIME, "--connect", monitor.endpoint],
        loopback(),
    )
    scenario = load_scenario(config.scenario)
    derived = config.derived_signals(scenario)
    expected = config.monitor_description(scenario)
    client = BatchRemote(RemoteConfig(run=run, connect=(monitor.endpoint, cosim.endpoint)), scenario, expected)
    actions = np.column_stack([np.linspace(-8.0, 2.0, N), np.zeros(N)])  # hard braking ends some episodes early
    try:
        with pytest.raises(RemoteRefused, match=f"BATCH_RESET with 2 seeds, this worker has {N} environments"):
            client.reset_batch([1, 2])
        _, rho = client.reset_batch(range(10, 10 + N))
        rows, statuses, signals = [rho], [], []
        for _ in range(scenario.steps):
            status, values, rho = client.step_batch(actions)
            rows.append(rho)
            statuses.append(status)
            signals.append(values)
            if (status != protocol.Status.RUNNING).all():
                break
    finally:
        client.close()
        launch.stop(cosim)
    with CoSimulation(scenario) as sim:
        monitor_ = OnlineMonitor(parse(resolve_spec(config.spec).text), scenario.dt, derived=derived)
        index = [sim.signal_names.index(name) for name in monitor_.signals]
        ended_early = 0
        for i in range(N):
            values = sim.reset(10 + i)
            monitor_.reset()
            reference = [monitor_.update({n: values[j] for n, j in zip(monitor_.signals, index)})]
            for k in range(len(statuses)):
                values = sim.step(actions[i].tolist())
                reference.append(monitor_.update({n: values[j] for n, j in zip(monitor_.signals, index)}))
                assert np.array_equal(signals[k][i], values)
                if sim.terminated_by is not None or sim.step_index >= scenario.steps:
                    assert statuses[k][i] == (
                        protocol.Status.TERMINATED if sim.terminated_by else protocol.Status.TRUNCATED
                    )
                    ended_early += sim.step_index < scenario.steps
                    break
            got = [row[i] for row in rows[: len(reference)]]
            assert got == reference, f"environment {i}"
            assert all(np.isnan(row[i]) for row in rows[len(reference) :])  # after its end: NaN
    assert ended_early >= 1
