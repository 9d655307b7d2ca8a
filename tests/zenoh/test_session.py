"""Session rules: loopback by default, 1 s lease, no multicast; TLS and user configs work."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import loopback, new_run, remote_env, start_monitor

from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.transport import launch
from pomsrl.transport.errors import TransportError, ZenohConfigError
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import CONFIG_DIR, ZenohSettings, build_config


def setting(config, key: str):
    return json.loads(config.get_json(key))


def test_default_session_listens_on_loopback_only_with_a_short_lease():
    config = build_config(ZenohSettings())
    assert setting(config, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert setting(config, "mode") == "peer"
    assert setting(config, "scouting/multicast/enabled") is False
    assert setting(config, "transport/link/tx/lease") == 1000


def test_command_line_endpoints_replace_the_files():
    config = build_config(ZenohSettings(str(CONFIG_DIR / "multi_host.json5"), ("tcp/10.0.0.5:7000",), ()))
    assert setting(config, "listen/endpoints") == ["tcp/10.0.0.5:7000"]
    assert setting(config, "connect/endpoints") == ["tls/192.168.1.10:7447"]
    assert setting(config, "transport/link/tls/enable_mtls") is True


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (
            ZenohSettings(listen=("127.0.0.1:7447",)),
            "listen endpoint '127.0.0.1:7447' is not a Zenoh locator: write it as tcp/HOST:PORT",
        ),
        (ZenohSettings(config="/nonexistent/z.json5"), "Zenoh config /nonexistent/z.json5 does not exist"),
    ],
)
def test_bad_settings_are_refused_clearly(settings, message):
    with pytest.raises(ZenohConfigError, match=re.escape(message)):
        build_config(settings)


def test_bad_run_names_are_refused():
    with pytest.raises(TransportError, match=r"run name 'a/b' is not allowed: use 1-64 characters"):
        Keys("a/b", "0")
    with pytest.raises(TransportError, match="not starting with '_'"):
        Keys("_service", "0")


def _certificates(folder: Path) -> None:
    """A CA and one peer certificate for 127.0.0.1, made with openssl."""

    def run(*arguments: str) -> None:
        subprocess.run(["openssl", *arguments], check=True, capture_output=True, cwd=folder, timeout=60)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=pomsrl test CA",
    )
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "peer-key.pem", "-out", "peer.csr", "-subj", "/CN=127.0.0.1")
    (folder / "san.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    run(
        "x509",
        "-req",
        "-in",
        "peer.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca-key.pem",
        "-CAcreateserial",
        "-out",
        "peer.pem",
        "-days",
        "2",
        "-extfile",
        "san.ext",
    )


def test_an_episode_over_mutual_tls_matches_in_process(tmp_path):
    certs = tmp_path / "certs"
    certs.mkdir()
    _certificates(certs)
    text = (CONFIG_DIR / "tls.json5").read_text().replace('"certs/', f'"{certs}/')
    config = tmp_path / "tls.json5"
    config.write_text(text)
    tls = lambda: f"tls/127.0.0.1:{launch.free_port()}"
    monitor = start_monitor("--zenoh", str(config), endpoint=tls())
    run = new_run()
    cosim = None
    try:
        cosim = launch.start(
            "cosim",
            [
                "cosim",
                "serve",
                "--run",
                run,
                "--lifetime",
                "120",
                "--zenoh",
                str(config),
                "--connect",
                monitor.endpoint,
            ],
            tls(),
        )
        remote = remote_env(run, monitor, cosim, config=str(config), listen=[tls()])
        local = CarFollowingEnv()
        try:
            rows = []
            for env in (remote, local):
                _, info = env.reset(seed=8)
                rhos = [info["rho"]] + [env.step(np.zeros(2, dtype=np.float32))[4]["rho"] for _ in range(50)]
                rows.append(rhos)
            assert rows[0] == rows[1]
        finally:
            remote.close()
            local.close()
        # mutual TLS: a session whose certificate another CA signed is refused, password or not
        stranger = tmp_path / "stranger"
        stranger.mkdir()
        _certificates(stranger)
        (stranger / "tls.json5").write_text((CONFIG_DIR / "tls.json5").read_text().replace('"certs/', f'"{stranger}/'))
        settings = ZenohSettings(str(stranger / "tls.json5"), (), (monitor.endpoint,), "agent")
        config = build_config(settings)
        config.insert_json5("mode", '"client"')
        config.insert_json5("listen/endpoints", "[]")
        with pytest.raises(zenoh.ZError):
            zenoh.open(config)
    finally:
        if cosim is not None:
            launch.stop(cosim)
        launch.stop(monitor)


def test_an_episode_through_a_router_only():
    # the three processes are clients of the router: they know nothing but its endpoint
    client = str(CONFIG_DIR / "client.json5")
    router = launch.start("router", ["router", "--lifetime", "120"], loopback())
    run = new_run()
    services = [router]
    try:
        services.append(start_monitor("--zenoh", client, connect=(router.endpoint,)))
        services.append(
            launch.start(
                "cosim",
                ["cosim", "serve", "--run", run, "--lifetime", "120", "--zenoh", client, "--connect", router.endpoint],
                loopback(),
            )
        )
        remote = remote_env(run, router, config=client)
        local = CarFollowingEnv()
        try:
            rows = []
            for env in (remote, local):
                _, info = env.reset(seed=9)
                rows.append([info["rho"]] + [env.step(np.zeros(2, dtype=np.float32))[4]["rho"] for _ in range(50)])
            assert rows[0] == rows[1]
        finally:
            remote.close()
            local.close()
    finally:
        for service in reversed(services):
            launch.stop(service)


def test_service_command_lines_refuse_bad_options(capsys):
    from pomsrl.app.cli import main

    assert main(["cosim", "serve", "--listen", "127.0.0.1:7447"]) == 1
    assert "listen endpoint '127.0.0.1:7447' is not a Zenoh locator" in capsys.readouterr().err
    assert main(["monitor", "serve", "--param", "t_react"]) == 1
    assert "--param 't_react': write NAME=NUMBER, e.g. t_react=1.2" in capsys.readouterr().err
    assert main(["cosim", "serve", "--run", "bad/run"]) == 1
    assert "run name 'bad/run' is not allowed" in capsys.readouterr().err
