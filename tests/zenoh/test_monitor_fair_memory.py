"""The monitor's memory bound is shared fairly between runs, and an evicted episode says so.

Before: beyond ``--max-state-mb`` the monitor dropped the least recently used episode whoever
it belonged to, so a cosim-role peer of another run sending ~100 large-window EPISODE_STARTs
per second evicted the real run's episode again and again (``dropping the state of r1/0``)
whenever its agent paused between steps (a learning update), and the agent got
MonitorUnavailable with "was it started mid-episode?". Now the run holding the most state
gives up its own least recently used episode, and a step of an evicted episode is told why.
Real processes: a monitor, a cosim and an agent of run r1, and a flooding session of run r2.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from conftest import new_run, remote_env, start_cosim, start_monitor

from pomsrl.transport import launch, protocol
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, open_session

NAMES = ("d_b", "d_f", "lat_offset", "v", "v_b", "v_f")
WINDOW_DT = 2.0 / 90_000
"""The default spec's two 2 s windows at this dt hold 180 000 samples: about 3 MB of state."""
FLOOD_PER_S = 100
FLOOD_S = 4.0
STEPS = 20
PAUSE_S = 0.1
"""The agent's pause between steps (a learning update): the flood starts 10 episodes meanwhile."""


def _flood(session, run: str, stop: threading.Event, sent: list[int]) -> None:
    deadline = time.monotonic() + FLOOD_S
    while not stop.is_set() and time.monotonic() < deadline:
        worker = len(sent)
        start = protocol.EpisodeStart(worker + 1, 0.0, (20.0,) * len(NAMES), NAMES, WINDOW_DT, 10)
        session.put(Keys(run, f"w{worker}").signals, protocol.encode(start))
        sent.append(worker)
        time.sleep(1.0 / FLOOD_PER_S)


def test_a_flooding_run_evicts_its_own_episodes_not_another_runs():
    monitor = start_monitor("--max-state-mb", "16")
    run, flooder_run = new_run(), new_run()
    cosim = start_cosim(run, (monitor.endpoint,))
    # a start costs the monitor ~2 ms (building a 3 MB state): the flood takes a fifth of a core, yet on 2
    # shared cores a reply can still be late past 2 s; this test is about eviction, not latency
    env = remote_env(run, monitor, cosim, reply_timeout_s=10.0)
    stop, sent = threading.Event(), []
    errors: list[protocol.Error] = []
    try:
        with open_session(ZenohSettings(connect=(monitor.endpoint,), role="cosim")) as hostile:
            subscriber = hostile.declare_subscriber(
                f"pomsrl/{flooder_run}/*/error",
                lambda sample: errors.append(protocol.decode(sample.payload.to_bytes())),
            )
            time.sleep(0.5)
            env.reset(seed=4)
            flood = threading.Thread(target=_flood, args=(hostile, flooder_run, stop, sent), daemon=True)
            flood.start()
            stepped = 0
            try:
                for _ in range(STEPS):
                    time.sleep(PAUSE_S)
                    _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
                    assert np.isfinite(info["rho"])
                    stepped += 1
                    if terminated or truncated:
                        env.reset(seed=5)
            finally:
                stop.set()
                flood.join(FLOOD_S + 1)
            # the flooder's first episode was evicted: its next step is told so
            hostile.put(
                Keys(flooder_run, "w0").signals, protocol.encode(protocol.StepResult(1, 1, 0.1, 0, (20.0,) * 6))
            )
            deadline = time.monotonic() + 5
            while not any(e.episode == 1 and e.step == 1 for e in errors) and time.monotonic() < deadline:
                time.sleep(0.05)
            subscriber.undeclare()
    finally:
        env.close()
        launch.stop(cosim)
        launch.stop(monitor)
    log = monitor.log()
    victims = log.count(f"dropping the state of {run}/")
    print(
        f"flood: {len(sent)} large-window starts of run r2 in {FLOOD_S:g} s; agent steps {stepped}/{STEPS}; "
        f"episodes of r1 evicted: {victims}; of r2: {log.count(f'dropping the state of {flooder_run}/')}"
    )
    assert stepped == STEPS and victims == 0
    (told,) = [e for e in errors if (e.episode, e.step) == (1, 1)]
    assert "dropped the episode's state earlier" in told.text and "--max-state-mb 16" in told.text, told.text
    assert "mid-episode" not in told.text
