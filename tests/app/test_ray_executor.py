"""The comparison on a real two-node Ray cluster: the same numbers as the local executor, and a
killed worker survived.

The cluster is a head and a second node, each ``ray start`` in a network namespace of its own
(test hosts joined by a veth pair: Ray binds to a host's addresses, not only to loopback), one
CPU each. The driver runs in the head's namespace. Skipped with the reason when Ray (the
``ray`` extra) or network namespaces (root, iproute2) are missing.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from tiny_run import tiny_config

pytest.importorskip("ray", reason="the Ray executor is an optional extra: pip install 'pomsrl[ray]'")

RAY = str(Path(sys.executable).parent / "ray")
CONFIG = tiny_config(learning_starts=200, eval_episodes=2, checkpoint_every=300)


def _stop_processes_in(namespaces: tuple[str, ...]) -> None:
    """Stop every process of the test's cluster: those in its namespaces. (``ray stop`` would stop
    every Ray node of this machine, a user's own sweep included.)"""
    for number in (signal.SIGTERM, signal.SIGKILL):
        for pid in _pids_in(namespaces):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, number)
        time.sleep(3 if number == signal.SIGTERM else 0)


def _pids_in(namespaces: tuple[str, ...]) -> list[int]:
    """The processes of the network namespaces: this test's cluster and nothing else of the machine."""
    pids = []
    for namespace in namespaces:
        listed = subprocess.run(["ip", "netns", "pids", namespace], capture_output=True, text=True, timeout=10)
        pids += [int(pid) for pid in listed.stdout.split()]
    return pids


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _ip(*arguments: str) -> None:
    subprocess.run(["ip", *arguments], check=True, capture_output=True, text=True, timeout=10)


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, str, tuple[str, str]]]:
    """A head node and a worker node in two namespaces; yields (head namespace, head address, both namespaces)."""
    tag = f"{os.getpid() % 10000}{random.randrange(100)}"
    head, worker = f"rayH{tag}", f"rayW{tag}"
    subnet = f"10.{random.randrange(100, 250)}.{random.randrange(1, 250)}"
    try:
        _ip("netns", "add", head)
    except (OSError, subprocess.CalledProcessError) as error:
        pytest.skip(f"network namespaces unavailable (needs root and iproute2): {getattr(error, 'stderr', error)}")
    # Ray's socket paths (its session folder inside --temp-dir) must stay under the 107 bytes of an
    # AF_UNIX address: pytest's own temp folders (longer under xdist) can exceed it, /tmp/rayXXXX cannot.
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    try:
        _ip("netns", "add", worker)
        _ip("link", "add", f"rh{tag}", "type", "veth", "peer", "name", f"rw{tag}")
        for namespace, device, address in ((head, f"rh{tag}", f"{subnet}.1"), (worker, f"rw{tag}", f"{subnet}.2")):
            _ip("link", "set", device, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", device)
            _ip("-n", namespace, "link", "set", device, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
        common = ["--num-cpus", "1", "--disable-usage-stats", "--object-store-memory", "80000000"]
        for namespace, arguments in (
            (
                head,
                [
                    "--head",
                    "--port",
                    "6379",
                    "--node-ip-address",
                    f"{subnet}.1",
                    "--include-dashboard=false",
                    "--temp-dir",
                    str(temp),
                ],
            ),
            (worker, ["--address", f"{subnet}.1:6379", "--node-ip-address", f"{subnet}.2"]),
        ):
            started = subprocess.run(
                ["ip", "netns", "exec", namespace, RAY, "start", *arguments, *common],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert started.returncode == 0, started.stderr[-2000:]
        yield head, f"{subnet}.1:6379", (head, worker)
    finally:
        _stop_processes_in((head, worker))
        for namespace in (head, worker):
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True, timeout=10)
        shutil.rmtree(temp, ignore_errors=True)


def _compare(
    out: Path, config: Path, *extra: str, namespace: str | None = None, background: bool = False, seeds: str = "1"
) -> subprocess.Popen | subprocess.CompletedProcess:
    command = [
        sys.executable,
        "-m",
        "pomsrl",
        "experiment",
        "compare",
        "--algos",
        "ddpg,rrs-sddpg",
        "--seeds",
        seeds,
        "--config",
        str(config),
        "--out",
        str(out),
        "--baselines",
        "none",
        *extra,
    ]
    if namespace:
        command = ["ip", "netns", "exec", namespace, *command]
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    if background:
        return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=environment)
    return subprocess.run(command, capture_output=True, text=True, timeout=600, env=environment)


def _rows(out: Path, algo: str, seed: int = 0) -> list[dict]:
    return [json.loads(line) for line in (out / algo / f"seed-{seed}" / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("config") / "tiny.toml"
    path.write_text(CONFIG)
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, config: Path) -> Path:
    """The same small sweep on the local executor."""
    out = tmp_path_factory.mktemp("local")
    done = _compare(out, config, "--episodes", "4")
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_a_sweep_of_packs_on_ray_equals_the_local_executor(cluster, config, tmp_path) -> None:
    namespace, address, _ = cluster
    packs = ("--episodes", "4", "--seeds-per-process", "2")
    local = _compare(tmp_path / "local", config, *packs, seeds="2")
    assert local.returncode == 0, local.stdout + local.stderr
    done = _compare(
        tmp_path / "ray", config, *packs, "--executor", "ray", "--address", address, namespace=namespace, seeds="2"
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "2/2 done, 0 running, 0 queued, 0 failed" in done.stdout  # one task per pack of two seeds
    for algo in ("ddpg", "rrs-sddpg"):
        for seed in (0, 1):
            assert _rows(tmp_path / "ray", algo, seed) == _rows(tmp_path / "local", algo, seed)
        assert _rows(tmp_path / "ray", algo, 0) != _rows(tmp_path / "ray", algo, 1)


def test_a_killed_worker_is_rescheduled_and_the_run_finishes_with_the_same_numbers(
    cluster, config, reference, tmp_path
) -> None:
    """Also the plain case: a sweep on Ray ends with the local executor's numbers (a killed worker
    only delays its run), so no separate run without a kill is needed."""
    namespace, address, namespaces = cluster
    driver = _compare(
        tmp_path,
        config,
        "--episodes",
        "4",
        "--executor",
        "ray",
        "--address",
        address,
        namespace=namespace,
        background=True,
    )
    try:
        checkpoint = tmp_path / "ddpg" / "seed-0" / "checkpoint.pt"
        deadline = time.monotonic() + 300
        while not checkpoint.exists():
            assert driver.poll() is None, driver.stdout.read() if driver.stdout else ""
            assert time.monotonic() < deadline, "no checkpoint within 300 s"
            time.sleep(0.2)
        workers = [pid for pid in _pids_in(namespaces) if b"ray::_timed_value" in _cmdline(pid)]
        assert workers, "no Ray worker is running a task"
        for pid in workers:
            os.kill(int(pid), signal.SIGKILL)
        output, _ = driver.communicate(timeout=600)
    finally:
        driver.kill()
    assert driver.returncode == 0, output
    assert "2/2 done, 0 running, 0 queued, 0 failed" in output and "FAILED" not in output
    for algo in ("ddpg", "rrs-sddpg"):
        assert _rows(tmp_path, algo) == _rows(reference, algo)
