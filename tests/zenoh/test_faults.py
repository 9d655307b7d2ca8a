"""Faults with real processes: bad messages, killed and crashed peers, FMU failures, signals."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import new_run, remote_env, start_cosim, start_monitor
from pythonfmu_build import build_with_pythonfmu

from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.tasks.remote import NEW_MONITOR_LINK_S
from pomsrl.transport import launch, protocol
from pomsrl.transport.errors import CosimUnavailable, MonitorUnavailable, RemoteRefused, TransportError
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, open_session

ACTION = np.array([0.0, 0.0], dtype=np.float32)


class Listener:
    """A test's own Zenoh session that records the ERROR messages of one worker."""

    def __init__(self, keys: Keys, *services: launch.ServiceProcess) -> None:
        self.keys = keys
        endpoints = tuple(s.endpoint for s in services)
        self.session = open_session(ZenohSettings(connect=endpoints, role="agent"))
        # the access rules let only a cosim publish signals (tests/zenoh/test_auth.py)
        self.as_cosim = open_session(ZenohSettings(connect=endpoints, role="cosim"))
        self.errors: list[protocol.Error] = []
        self.arrived = threading.Event()
        self.subscriber = self.session.declare_subscriber(keys.error, self._on_error)
        time.sleep(0.3)  # let the services learn the subscription before we provoke errors

    def _on_error(self, sample) -> None:
        self.errors.append(protocol.decode(sample.payload.to_bytes()))
        self.arrived.set()

    def provoke(self, key: str, data: bytes) -> protocol.Error:
        self.arrived.clear()
        count = len(self.errors)
        deadline = time.monotonic() + 10.0
        while True:  # again until answered: under load a link may still be forming
            (self.as_cosim if key.endswith("/signals") else self.session).put(key, data)
            if self.arrived.wait(0.5) or time.monotonic() > deadline:
                break
        assert self.arrived.is_set(), f"no ERROR came back for {data!r} on {key}"
        return self.errors[count]

    def close(self) -> None:
        self.session.close()
        self.as_cosim.close()


def test_bad_messages_are_dropped_answered_and_the_services_keep_serving(monitor, cosim):
    run, service = cosim
    keys = Keys(run, "0")
    listener = Listener(keys, monitor, service)
    try:
        cases = [
            (keys.action, b"PS\x01", protocol.Source.COSIM, "truncated message: 3 bytes"),
            (keys.action, b"PS\x07\x02" + bytes(8), protocol.Source.COSIM, "protocol version 7, this process speaks 1"),
            (
                keys.action,
                protocol.encode(protocol.Action(5, 1, (0.0, 0.0))),
                protocol.Source.COSIM,
                "no episode is running: send RESET first",
            ),
            (
                keys.action,
                protocol.encode(protocol.Robustness(5, 1, 0.0)),
                protocol.Source.COSIM,
                "Robustness is not a request the cosim takes",
            ),
            (keys.signals, b"garbage!" * 3, protocol.Source.MONITOR, "magic is b'ga'"),
            (
                keys.signals,
                protocol.encode(protocol.StepResult(77, 3, 0.3, protocol.Status.RUNNING, (1.0,))),
                protocol.Source.MONITOR,
                "step 3 of episode 77, whose EPISODE_START this monitor never saw",
            ),
        ]
        for key, data, source, text in cases:
            error = listener.provoke(key, data)
            assert error.source is source and text in error.text, error
        # an action out of order inside a running episode is refused with the expected step
        env = remote_env(run, monitor, service)
        try:
            env.reset(seed=4)
            error = listener.provoke(keys.action, protocol.encode(protocol.Action(env.backend.episode, 9, (0.0, 0.0))))
            assert "step 9 out of order" in error.text and "expects step 1" in error.text
            assert (error.episode, error.step) == (env.backend.episode, 9)
            for _ in range(20):  # the episode goes on undisturbed
                _, _, terminated, truncated, info = env.step(ACTION)
            assert np.isfinite(info["rho"]) and not terminated
        finally:
            env.close()
    finally:
        listener.close()
    assert service.process.poll() is None and monitor.process.poll() is None


def test_bad_start_value_is_refused_with_the_cosim_message(monitor, cosim):
    run, service = cosim
    env = remote_env(run, monitor, service)
    try:
        with pytest.raises(RemoteRefused, match=r"start value override 'nonsense': write it as instance.variable"):
            env.reset(seed=1, options={"start_values": {"nonsense": 1.0}})
        env.reset(seed=1)
    finally:
        env.close()


def restart_monitor(first: launch.ServiceProcess, *arguments: str) -> launch.ServiceProcess:
    """A new monitor on the endpoint where ``first`` listened, as docs/protocol.md advises.

    The agent and the cosim re-dial the endpoints they were given until a peer answers there. A
    monitor on a new endpoint is found only through gossip, and a gossiped link lost to both
    sides dialling at once is not dialled again: the agent then never sees it (measured: 1 of
    36 restarts, three such loops in parallel beside two training runs).
    """
    return start_monitor(*arguments, endpoint=first.endpoint)


def test_killed_monitor_is_reported_at_once_and_a_restarted_one_serves_new_episodes():
    first = start_monitor()
    run = new_run()
    cosim = start_cosim(run, (first.endpoint,))
    env = remote_env(run, first, cosim)
    try:
        env.reset(seed=2)
        for _ in range(5):
            env.step(ACTION)
        first.process.kill()
        # noticed through the liveliness token (milliseconds), not the 2 s reply timeout
        with pytest.raises(MonitorUnavailable, match="no monitor is alive .*liveliness token disappeared"):
            for _ in range(100):
                env.step(ACTION)
        second = restart_monitor(first)
        try:
            env.backend._wait_for_peers(20.0)  # the new monitor's token reached the agent (bounded wait)
            observation, info = env.reset(seed=2)
            reference = CarFollowingEnv()
            expected, expected_info = reference.reset(seed=2)
            rows = [env.step(ACTION) for _ in range(30)]
            expected_rows = [reference.step(ACTION) for _ in range(30)]
            reference.close()
            assert info["rho"] == expected_info["rho"]
            assert [r[1:4] + (r[4]["rho"],) for r in rows] == [r[1:4] + (r[4]["rho"],) for r in expected_rows]
        finally:
            launch.stop(second)
    finally:
        env.close()
        launch.stop(cosim)
        launch.stop(first)


@contextmanager
def waiting_client_after_monitor_loss(*replacement_arguments: str):
    """A client in wait mode whose monitor is stopped mid-episode and replaced by a new one.

    Yields (env, info of the step that noticed the loss); every process stops on exit.
    """
    first = start_monitor()
    run = new_run()
    cosim = start_cosim(run, (first.endpoint,))
    env = remote_env(run, first, cosim, monitor_wait_s=30.0)
    try:
        env.reset(seed=3)
        env.step(ACTION)
        launch.stop(first)
        lost = env.step(ACTION)
        second = restart_monitor(first, *replacement_arguments)
        try:
            yield env, lost
        finally:
            launch.stop(second)
    finally:
        env.close()
        launch.stop(cosim)


def test_waiting_client_ends_the_episode_and_continues_when_the_monitor_returns():
    with waiting_client_after_monitor_loss() as (env, (_, reward, terminated, truncated, info)):
        assert truncated and not terminated and reward == 0.0 and "no monitor is alive" in info["monitor_error"]
        env.reset(seed=3)
        _, _, _, _, info = env.step(ACTION)
        assert np.isfinite(info["rho"])


def test_waiting_client_refuses_a_replacement_monitor_with_other_limits():
    with (
        waiting_client_after_monitor_loss("--param", "t_react=0.5") as (env, _),
        pytest.raises(
            TransportError, match=r"computes something else .*limits t_react=0.5.*expected .*limits t_react=1.0"
        ),
    ):
        env.reset(seed=3)


def test_a_reset_unanswered_by_a_new_monitor_is_sent_again_for_a_bounded_time(tmp_path, caplog):
    # gossip off for the cosim and the monitor: both reach the agent, never each other, so the
    # monitor never sees the episode and no RESET can be answered
    isolated = tmp_path / "no-gossip.json5"
    isolated.write_text(
        '{mode: "peer", scouting: {multicast: {enabled: false}, gossip: {enabled: false}},'
        " transport: {link: {tx: {lease: 1000, keep_alive: 4}}}}"
    )
    monitor = start_monitor("--zenoh", str(isolated))
    run = new_run()
    cosim = start_cosim(run, (), extra=("--zenoh", str(isolated)))
    env = remote_env(run, monitor, cosim)
    before = env.backend.episode
    try:
        with (
            caplog.at_level(logging.INFO, "pomsrl.tasks.remote"),
            pytest.raises(MonitorUnavailable, match=r"no reply \(the monitor's robustness\) within 2 s"),
        ):
            env.reset(seed=1)
        again = [r for r in caplog.records if "sending the RESET again" in r.getMessage()]
        # every try waits the 2 s reply timeout; the last one starts before NEW_MONITOR_LINK_S ends
        assert 1 <= len(again) <= NEW_MONITOR_LINK_S / 2, [r.getMessage() for r in again]
        assert env.backend.episode == before + len(again) + 1  # each try is a new episode
    finally:
        env.close()
        launch.stop(cosim)
        launch.stop(monitor)


def test_crashed_cosim_is_reported_and_the_monitor_keeps_serving_other_runs(monitor, cosim):
    other_run, other = cosim
    run = new_run()
    doomed = start_cosim(run, (monitor.endpoint,))
    env = remote_env(run, monitor, doomed)
    survivor = remote_env(other_run, monitor, other)
    try:
        env.reset(seed=5)
        env.step(ACTION)
        os.kill(doomed.process.pid, signal.SIGSEGV)  # what a segfaulting FMU does to its process
        # the supervisor itself is killed here: its token or the child's goes first
        gone = f"run {run} worker 0: the (cosim process|supervisor of the cosim process) is gone"
        with pytest.raises(CosimUnavailable, match=gone):
            for _ in range(100):
                env.step(ACTION)
        assert doomed.process.wait(5) == -signal.SIGSEGV
        survivor.reset(seed=5)
        _, _, _, _, info = survivor.step(ACTION)
        assert np.isfinite(info["rho"])
    finally:
        env.close()
        survivor.close()
        launch.stop(doomed)


def scenario_with_faulty_fmu(out: Path, fault: str) -> Path:
    """The default scenario plus a third-party FMU (pythonfmu's ForceCar) with ``fault`` at t = 0.5 s."""
    fmu = build_with_pythonfmu("ForceCar", out)
    text = DEFAULT_SCENARIO.read_text()
    text += (
        f'\n[instances.faulty]\nfmu = "{fmu}"\nparameters = {{ start_speed = 20.0, mass = 1500.0, {fault} = 0.5 }}\n'
    )
    path = out / "faulty.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def faulty_scenario(tmp_path_factory) -> Path:
    """A scenario whose third-party FMU returns an error from doStep at t = 0.5 s."""
    return scenario_with_faulty_fmu(tmp_path_factory.mktemp("faulty"), "fail_at_time")


def test_segfaulting_fmu_is_named_by_the_cosim_supervisor(monitor, tmp_path):
    scenario = scenario_with_faulty_fmu(tmp_path, "segfault_at_time")
    run = new_run()
    cosim = launch.start(
        "cosim",
        ["cosim", "serve", str(scenario), "--run", run, "--lifetime", "120", "--connect", monitor.endpoint],
        f"tcp/127.0.0.1:{launch.free_port()}",
    )
    env = CarFollowingEnv(scenario=str(scenario), zenoh={"run": run, "connect": [monitor.endpoint, cosim.endpoint]})
    try:
        env.reset(seed=6)
        with pytest.raises(
            CosimUnavailable,
            match=r"died from SIGSEGV in instance 'faulty' \(ForceCar.fmu\) "
            r"during episode \d+ step 6",
        ):
            for _ in range(10):
                env.step(ACTION)
        assert cosim.process.wait(5) == 128 + signal.SIGSEGV
    finally:
        env.close()
        launch.stop(cosim)


def test_fmu_failure_names_the_instance_as_in_process(monitor, faulty_scenario):
    run = new_run()
    cosim = launch.start(
        "cosim",
        ["cosim", "serve", str(faulty_scenario), "--run", run, "--lifetime", "120", "--connect", monitor.endpoint],
        f"tcp/127.0.0.1:{launch.free_port()}",
    )
    results = []
    zenoh = {"run": run, "connect": [monitor.endpoint, cosim.endpoint]}
    try:
        for options in (zenoh, {}):
            env = CarFollowingEnv(scenario=str(faulty_scenario), zenoh=options)
            try:
                env.reset(seed=6)
                steps = [env.step(ACTION) for _ in range(6)]
                results.append(steps[-1])
                assert np.isfinite(steps[-2][4]["rho"])  # the step before the failure was monitored
            finally:
                env.close()
    finally:
        launch.stop(cosim)
    (_, reward, terminated, truncated, info), (_, reward_in, terminated_in, _, info_in) = results
    assert terminated and not truncated and reward == 0.0
    assert "instance 'faulty'" in info["fmu_error"] and "failed at t=0.5 s" in info["fmu_error"]
    assert info["fmu_error"] == info_in["fmu_error"] and terminated_in and reward_in == 0.0


@pytest.mark.parametrize("signal_number", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_every_service_cleanly_within_a_second(signal_number):
    monitor = start_monitor()
    cosim = start_cosim(new_run(), (monitor.endpoint,))
    for service in (cosim, monitor):
        assert launch.stop(service, grace_s=1.0, signal_number=signal_number) == 0, service.log()[-2000:]
        assert service.stop_seconds is not None  # exited by itself, not killed after the grace period


def test_a_missing_cosim_and_a_mismatched_monitor_are_refused_at_start(monitor, cosim):
    with pytest.raises(
        CosimUnavailable,
        match=r"no cosim process serves run nobody worker 0 .* after 1 s: start "
        r"`pomsrl cosim serve SCENARIO --run nobody --worker 0`",
    ):
        remote_env("nobody", monitor, connect_timeout_s=1.0)
    run, service = cosim
    with pytest.raises(
        TransportError,
        match=r"computes something else than this environment is configured for: "
        r"its d_b_safe is 'rear->ego safe gap: min over .*CasADi-derived.*', "
        r"expected 'rear->ego safe gap as printed in the paper.*Restart the monitor",
    ):
        CarFollowingEnv(safe_distance="paper", zenoh={"run": run, "connect": [monitor.endpoint, service.endpoint]})


def test_a_frozen_monitor_is_noticed_through_the_1_s_lease():
    monitor = start_monitor()
    run = new_run()
    cosim = start_cosim(run, (monitor.endpoint,))
    env = remote_env(run, monitor, cosim, reply_timeout_s=5.0)
    try:
        env.reset(seed=2)
        env.step(ACTION)
        monitor.process.send_signal(signal.SIGSTOP)  # alive but silent: only the lease can tell
        # with the default 10 s lease the 5 s reply timeout would fire first ("no reply ... within 5 s")
        with pytest.raises(MonitorUnavailable, match="no monitor is alive .*liveliness token disappeared"):
            env.step(ACTION)
    finally:
        monitor.process.send_signal(signal.SIGCONT)
        env.close()
        launch.stop(cosim)
        launch.stop(monitor)
