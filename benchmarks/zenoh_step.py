"""Per-step round trip agent -> cosim -> monitor -> agent over Zenoh, against its yardsticks.

Run: ``python -m benchmarks.zenoh_step [--quick]`` (after ``pomsrl fmus build``). All rows come from one
run on one machine, side by side:

- *zenoh ping-pong*: a bare put/echo/put round trip between two Python processes (the echo
  process republishes in its callback), the floor any distributed step sits on;
- *in-process step*: ``CarFollowingEnv.step`` with the co-simulation and monitor in-process;
- *distributed step*: the same ``env.step`` over ``pomsrl cosim serve`` and ``pomsrl monitor
  serve`` (three processes, three hops: action, signals, robustness);
- *backend step*: the distributed step without the env's own work (``RemoteBackend.step``);
- *batched step*: ``BatchRemote.step_batch`` with BATCH environments per message (``pomsrl cosim
  serve --envs BATCH``); its steps/s counts env-steps;
- *encode+decode*: the binary STEP message vs the same content as JSON.

Latencies are per step in microseconds (p50, p99); steps/s is lockstep, no learning.
"""

from __future__ import annotations

import json
import statistics
import sys
import threading
import time

import numpy as np

from benchmarks.report import Size, argument_parser, write_report

STEPS = Size(full=3000, quick=300)
"""Timed steps per env row (the batched row: a tenth, of BATCH env-steps each)."""
BATCH = 64
PINGS = Size(full=3000, quick=300)
CODEC_CALLS = Size(full=10_000, quick=1_000)
"""encode+decode calls per timed run (median of 5)."""
ECHO_IN, ECHO_OUT = "pomsrl/bench/0/ping", "pomsrl/bench/0/pong"


def _percentiles(samples_s: list[float]) -> dict[str, float]:
    us = np.array(samples_s) * 1e6
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "steps_per_s": float(len(us) / (us.sum() / 1e6)),
    }


def echo(endpoint: str) -> None:
    """The echo process: republish every ping as a pong from the callback, until stdin closes."""
    from pomsrl.transport.session import ZenohSettings, open_session

    session = open_session(ZenohSettings(listen=(endpoint,)))
    publisher = session.declare_publisher(ECHO_OUT, express=True)
    subscriber = session.declare_subscriber(ECHO_IN, lambda sample: publisher.put(sample.payload))  # noqa: F841
    print("echo ready", flush=True)
    sys.stdin.read()
    session.close()


def ping_pong(endpoint: str, pings: int) -> list[float]:
    """Round trips of a 20-byte message to the echo process."""
    from pomsrl.transport.session import ZenohSettings, open_session

    session = open_session(ZenohSettings(connect=(endpoint,)))
    arrived = threading.Event()
    subscriber = session.declare_subscriber(ECHO_OUT, lambda sample: arrived.set())  # noqa: F841
    publisher = session.declare_publisher(ECHO_IN, express=True)
    time.sleep(0.5)
    payload = bytes(20)
    samples = []
    for i in range(pings + 200):
        arrived.clear()
        start = time.perf_counter()
        publisher.put(payload)
        if not arrived.wait(2.0):
            raise RuntimeError("the echo process stopped answering")
        if i >= 200:
            samples.append(time.perf_counter() - start)
    session.close()
    return samples


def env_steps(env, steps: int, timer) -> list[float]:
    """Time ``steps`` steps of a gentle policy (resetting at episode ends)."""
    env.reset(seed=0)
    action = np.array([0.0, 0.0], dtype=np.float32)
    samples = []
    episode = 0
    for _ in range(steps):
        start = time.perf_counter()
        terminated, truncated = timer(action)
        samples.append(time.perf_counter() - start)
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
    return samples


def batched(config, monitor, steps: int) -> dict[str, float]:
    """Env-step latency and throughput with BATCH environments per message."""
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.tasks.remote import BatchRemote, RemoteConfig
    from pomsrl.transport import launch

    cosim = launch.start(
        "cosim",
        ["cosim", "serve", "--run", "batch", "--envs", str(BATCH), "--lifetime", "600", "--connect", monitor.endpoint],
        f"tcp/127.0.0.1:{launch.free_port()}",
        verbose=False,
    )
    client = BatchRemote(
        RemoteConfig(run="batch", connect=(monitor.endpoint, cosim.endpoint)),
        load_scenario(config.scenario),
        config.monitor_description(load_scenario(config.scenario)),
    )
    try:
        actions = np.zeros((BATCH, 2))
        samples, episode = [], 0
        client.reset_batch(range(BATCH))
        while len(samples) < steps // 10:
            start = time.perf_counter()
            status, _, _ = client.step_batch(actions)
            samples.append((time.perf_counter() - start) / BATCH)
            if (status != 0).all():
                episode += 1
                client.reset_batch(range(episode * BATCH, (episode + 1) * BATCH))
    finally:
        client.close()
        launch.stop(cosim)
    return _percentiles(samples)


def main(quick: bool = False) -> None:
    import subprocess

    steps, calls = STEPS(quick), CODEC_CALLS(quick)
    from pomsrl.carfollowing.env import CarFollowingConfig, CarFollowingEnv
    from pomsrl.transport import launch, protocol

    rows = []
    echo_endpoint = f"tcp/127.0.0.1:{launch.free_port()}"
    echo_process = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.zenoh_step", "echo", echo_endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        echo_process.stdout.readline()
        rows.append({"case": "zenoh ping-pong (2 processes)", **_percentiles(ping_pong(echo_endpoint, PINGS(quick)))})
    finally:
        echo_process.stdin.close()
        echo_process.wait(5)

    config = CarFollowingConfig()
    monitor = launch.start(
        "monitor",
        config.monitor_arguments() + ["--lifetime", "600"],
        f"tcp/127.0.0.1:{launch.free_port()}",
        verbose=False,
    )
    cosim = launch.start(
        "cosim",
        ["cosim", "serve", "--run", "bench", "--lifetime", "600", "--connect", monitor.endpoint],
        f"tcp/127.0.0.1:{launch.free_port()}",
        verbose=False,
    )
    try:
        local = CarFollowingEnv()
        remote = CarFollowingEnv(zenoh={"run": "bench", "connect": [monitor.endpoint, cosim.endpoint]})

        def env_timer(env):
            def run(action):
                _, _, terminated, truncated, _ = env.step(action)
                return terminated, truncated

            return run

        def backend_timer(action):
            outcome = remote.backend.step((0.0, 0.0))
            return outcome.terminated_by is not None, outcome.step_index >= remote.scenario.steps

        rows.append({"case": "in-process env.step", **_percentiles(env_steps(local, steps, env_timer(local)))})
        rows.append({"case": "distributed env.step", **_percentiles(env_steps(remote, steps, env_timer(remote)))})
        rows.append({"case": "distributed backend.step", **_percentiles(env_steps(remote, steps, backend_timer))})
        stale = remote.backend.stale
        local.close()
        remote.close()
        rows.append({"case": f"distributed batch of {BATCH} (per env-step)", **batched(config, monitor, steps)})
    finally:
        launch.stop(cosim)
        launch.stop(monitor)

    signals = tuple(float(i) * 1.1 for i in range(11))
    message = protocol.StepResult(12345, 67, 6.7, protocol.Status.RUNNING, signals)
    binary = protocol.encode(message)
    as_json = json.dumps({"episode": 12345, "step": 67, "time": 6.7, "status": 0, "signals": list(signals)}).encode()
    codec = []
    for name, encode, decode in (
        ("binary", lambda: protocol.encode(message), protocol.decode),
        (
            "json",
            lambda: json.dumps(
                {"episode": 12345, "step": 67, "time": 6.7, "status": 0, "signals": list(signals)}
            ).encode(),
            json.loads,
        ),
    ):
        times = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(calls):
                decode(encode())
            times.append((time.perf_counter() - start) / calls)
        codec.append(
            {
                "encoding": name,
                "bytes": len(binary if name == "binary" else as_json),
                "encode_decode_us": statistics.median(times) * 1e6,
            }
        )
    payload = {
        "action": len(protocol.encode(protocol.Action(1, 1, (0.0, 0.0)))),
        "step": len(binary),
        "robustness": len(protocol.encode(protocol.Robustness(1, 1, 0.0))),
    }
    ping = rows[0]["p50_us"]
    distributed = rows[2]
    write_report(
        "zenoh_step",
        rows,
        quick=quick,
        codec=codec,
        payload_bytes_per_step=payload,
        total_bytes_per_step=sum(payload.values()),
        stale_replies=stale,
        distributed_over_ping_pong_p50=distributed["p50_us"] / ping,
        backend_over_ping_pong_p50=rows[3]["p50_us"] / ping,
    )
    for row in codec:
        print(f"  {row['encoding']:>6}: {row['bytes']} bytes, encode+decode {row['encode_decode_us']:.2f} us")
    print(
        f"  payload per step {payload} = {sum(payload.values())} bytes; "
        f"p50 over ping-pong: env.step {distributed['p50_us'] / ping:.2f}, backend.step {rows[3]['p50_us'] / ping:.2f}"
    )


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "echo":
        echo(sys.argv[2])
    else:
        main(**vars(argument_parser(__doc__).parse_args()))
