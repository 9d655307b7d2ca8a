"""Issue 12, item 2: the monitor's memory stays bounded whatever the episode starts ask for.

Before: each EPISODE_START of ~120 bytes with a tiny dt (2e-7 s) allocated 300-540 MB for the
window, the per-dt pool kept it forever (also for starts refused for missing signals), and
twelve accepted starts took the monitor to 3.8 GB. Now a window beyond MAX_STATE_SAMPLES is
refused before anything is allocated, with a reply that says so, refused starts allocate
nothing, and live plus pooled states are bounded by ``--max-state-mb``. The test drives the
real monitor process with an adversarial sequence and reads its peak RSS (VmHWM).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from conftest import new_run, start_monitor

from pomsrl.monitor.program import MAX_STATE_SAMPLES
from pomsrl.transport import launch, protocol
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, open_session

LIMIT_MB = 300


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM in /proc/PID/status")


def test_adversarial_episode_starts_keep_the_monitor_under_300_mb():
    monitor = start_monitor("--max-state-mb", "64")
    run = new_run()
    names = ("d_b", "d_f", "lat_offset", "v", "v_b", "v_f")
    replies: list[protocol.Message] = []
    arrived = threading.Condition()

    def on_reply(sample) -> None:
        with arrived:
            replies.append(protocol.decode(sample.payload.to_bytes()))
            arrived.notify_all()

    try:
        baseline = _peak_rss_mb(monitor.process.pid)
        with open_session(ZenohSettings(connect=(monitor.endpoint,), role="cosim")) as session:
            subscribers = [
                session.declare_subscriber(f"pomsrl/{run}/*/robustness", on_reply),
                session.declare_subscriber(f"pomsrl/{run}/*/error", on_reply),
            ]
            time.sleep(0.5)

            def send(worker: int, dt: float, signal_names: tuple[str, ...] = names) -> protocol.Message:
                with arrived:
                    count = len(replies)
                    start = protocol.EpisodeStart(worker + 1, 0.0, (20.0,) * len(signal_names), signal_names, dt, 10)
                    session.put(Keys(run, str(worker)).signals, protocol.encode(start))
                    assert arrived.wait_for(lambda: len(replies) > count, timeout=20), f"no reply for dt={dt}"
                    return replies[count]

            refused = [send(k, 2e-7) for k in range(12)]  # 10^7 samples each: refused, nothing kept
            refused += [send(k, 0.1, names[:-1]) for k in range(30)]  # a missing signal: refused before building
            # accepted starts of large windows (~12.8 MB each) in many workers and dt values:
            # the live and pooled states stay within --max-state-mb 64
            # (the default spec has two 2 s windows: 2N samples at dt = 2/N)
            accepted = [send(k, 2.0 / (MAX_STATE_SAMPLES // 2 - 100_000 + 1000 * k)) for k in range(12)]
            normal = send(99, 0.1)
            for subscriber in subscribers:
                subscriber.undeclare()
        peak = _peak_rss_mb(monitor.process.pid)
    finally:
        launch.stop(monitor)
    assert all(isinstance(reply, protocol.Error) for reply in refused)
    assert f"more than the limit of {MAX_STATE_SAMPLES}" in refused[0].text
    assert "lacks the signal(s) v_f" in refused[-1].text
    assert all(isinstance(reply, protocol.Robustness) for reply in accepted), accepted
    assert isinstance(normal, protocol.Robustness)
    print(f"monitor peak RSS: {baseline:.0f} MB at start, {peak:.0f} MB after the adversarial sequence")
    assert peak < LIMIT_MB, f"peak RSS {peak:.0f} MB (started at {baseline:.0f} MB)"
