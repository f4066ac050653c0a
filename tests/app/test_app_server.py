"""One process: uvicorn and viser side by side around one state, started and stopped cleanly."""

from __future__ import annotations

import argparse
import dataclasses
import socket
import threading

import httpx
import pytest

from app import cli_serve
from app.server import AppServer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_both_servers_share_the_state_and_stop(services, state):
    config = dataclasses.replace(state.config, port=free_port(), viser_port=free_port())
    server = AppServer(services, config)
    before = {t.name for t in threading.enumerate()}
    server.start()
    try:
        page, viewer = server.urls
        assert page.startswith("http://127.0.0.1:") and viewer.endswith(f":{server.viewer_port}/")
        health = httpx.get(page + "api/health", timeout=10).json()
        assert health["viewer_port"] == server.viewer_port
        assert "<html" in httpx.get(viewer, timeout=10).text.lower()  # the viser client
        httpx.put(page + "api/current", json={"frame": 3}, timeout=30)
        assert state.current.frame == 3 and server.viewer.gui.frame_slider.value in (1, 3)
    finally:
        server.stop()
    with pytest.raises(httpx.HTTPError):
        httpx.get(page + "api/health", timeout=2)
    leftover = {t.name for t in threading.enumerate() if t.is_alive()} - before
    assert not {n for n in leftover if n.startswith("flowviz")}, leftover


def test_cli_arguments_follow_the_contract():
    p = argparse.ArgumentParser()
    cli_serve.add_arguments(p)
    a = p.parse_args([])
    assert (a.seq, a.data, a.checkpoint, a.host, a.port, a.viser_port) == (
        "09",
        None,
        None,
        "127.0.0.1",
        8000,
        8080,
    )
    a = p.parse_args(
        [
            "--seq",
            "03",
            "--data",
            "/k",
            "--checkpoint",
            "c.pt",
            "--host",
            "0.0.0.0",
            "--port",
            "9",
            "--viser-port",
            "10",
        ]
    )
    assert (a.seq, str(a.data), str(a.checkpoint), a.host, a.port, a.viser_port) == (
        "03",
        "/k",
        "c.pt",
        "0.0.0.0",
        9,
        10,
    )
    with pytest.raises(SystemExit):
        p.parse_args(["--port", "70000"])
    assert p.parse_args([]).camera_checkpoint is None
    assert str(p.parse_args(["--camera-checkpoint", "cam.pt"]).camera_checkpoint) == "cam.pt"
    assert p.parse_args([]).precision == "auto"
    assert p.parse_args(["--precision", "fp32"]).precision == "fp32"
    with pytest.raises(SystemExit):
        p.parse_args(["--precision", "fp16"])


def test_serve_precision_reaches_the_pipeline(monkeypatch):
    """--precision fp32 / bf16 sets the served pipeline's autocast; auto follows the CPU."""
    from appfixtures import StreetSequence, small_pipeline

    import app.bootstrap as bootstrap
    from app.config import ServeConfig
    from app.model_store import ModelOrigin
    from flowcore.model.precision import cpu_has_fast_bf16

    monkeypatch.setattr(
        bootstrap,
        "load_pipeline",
        lambda config: (small_pipeline(), ModelOrigin(None, untrained=True)),
    )
    for precision, want in (("fp32", False), ("bf16", True), ("auto", cpu_has_fast_bf16())):
        services = bootstrap.build_services(
            ServeConfig(precision=precision), opener=lambda seq, root: StreetSequence(3, name=seq)
        )
        assert services.state.pipeline().bf16_autocast is want, precision


def _fast_bootstrap(monkeypatch, *, no_catalogue: bool = False):
    """The small untrained pipeline instead of the shipped one; ``no_catalogue``: opening
    the catalogue fails the test (a bad camera checkpoint stops the start-up first)."""
    from appfixtures import small_pipeline

    import app.bootstrap as bootstrap
    from app.model_store import ModelOrigin

    monkeypatch.setattr(
        bootstrap,
        "load_pipeline",
        lambda config: (small_pipeline(), ModelOrigin(None, untrained=True)),
    )

    def refuse(*a, **k):
        raise AssertionError("the catalogue was opened")

    if no_catalogue:
        monkeypatch.setattr(bootstrap.Catalogue, "for_serve", refuse)
    return bootstrap


def test_serve_rejects_a_bad_camera_checkpoint(tmp_path, monkeypatch, capsys):
    from flowcore.cli import main
    from flowcore.model import ModelConfig, build_model
    from flowcore.train.checkpoint import save_checkpoint

    _fast_bootstrap(monkeypatch, no_catalogue=True)
    missing = tmp_path / "missing.pt"
    assert main(["serve", "--camera-checkpoint", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "--camera-checkpoint" in err and str(missing) in err and "no such file" in err
    cfg = ModelConfig(width_mult=0.25)
    grid = save_checkpoint(tmp_path / "grid.pt", build_model(cfg), cfg)
    assert main(["serve", "--camera-checkpoint", str(grid)]) == 2
    assert "not a camera checkpoint" in capsys.readouterr().err
    (tmp_path / "cut.pt").write_bytes(grid.read_bytes()[:1000])
    assert main(["serve", "--camera-checkpoint", str(tmp_path / "cut.pt")]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err


def test_serve_camera_checkpoint_reaches_the_state(tmp_path, monkeypatch, capsys):
    """--camera-checkpoint is loaded once into the state; without it the shipped camera.pt
    when the build ships one, else no camera network (and a note on stderr)."""
    from appfixtures import StreetSequence, make_camera_checkpoint

    from app.config import ServeConfig
    from flowcore.errors import FlowvizError

    bootstrap = _fast_bootstrap(monkeypatch)
    ckpt = make_camera_checkpoint(tmp_path / "camera.pt")

    def street(seq, root):
        return StreetSequence(3, name=seq)

    services = bootstrap.build_services(ServeConfig(camera_checkpoint=ckpt), opener=street)
    net = services.state.camera_network
    assert net is not None and net.path == ckpt
    assert services.camera.flow_sources == ("model", "dis", "gt")

    def none_shipped():
        raise FlowvizError("no shipped camera checkpoint in this build")

    monkeypatch.setattr(bootstrap, "default_camera_checkpoint_path", none_shipped)
    services = bootstrap.build_services(ServeConfig(), opener=street)
    assert services.state.camera_network is None and services.camera.default_flow == "dis"
    assert "camera flows dis and gt only" in capsys.readouterr().err
    shipped = bootstrap.load_camera_checkpoint(ckpt)[0]
    monkeypatch.setattr(bootstrap, "default_camera_checkpoint_path", lambda: ckpt)
    monkeypatch.setattr(bootstrap, "load_default_camera_network", lambda: shipped)
    assert bootstrap.build_services(ServeConfig(), opener=street).state.camera_network is shipped


def test_cli_refuses_bad_ids_and_port_clashes(capsys):
    p = argparse.ArgumentParser()
    cli_serve.add_arguments(p)
    assert cli_serve.run(p.parse_args(["--seq", "../x"])) == 2
    assert "does not match" in capsys.readouterr().err
    assert cli_serve.run(p.parse_args(["--port", "8000", "--viser-port", "8000"])) == 2


def test_other_hosts_are_served_only_with_a_token(monkeypatch, capsys):
    p = argparse.ArgumentParser()
    cli_serve.add_arguments(p)
    seen = {}

    def fake_build_services(config):
        seen["config"] = config
        raise SystemExit(0)  # stop before loading anything

    import app.bootstrap

    monkeypatch.setattr(app.bootstrap, "build_services", fake_build_services)
    with pytest.raises(SystemExit):
        cli_serve.run(p.parse_args(["--host", "0.0.0.0", "--allow-host", "box.lan"]))
    assert "token" in capsys.readouterr().err and seen["config"].host == "0.0.0.0"
    token = seen["config"].token
    assert token and len(token) >= 24 and token not in repr(seen["config"])
    assert seen["config"].allow_hosts == ("box.lan",)
    with pytest.raises(SystemExit):
        cli_serve.run(p.parse_args([]))
    assert "token" not in capsys.readouterr().err and seen["config"].is_loopback
    assert seen["config"].token is None


def test_bench_reports_switch_times_and_a_profile(monkeypatch):
    from appfixtures import make_services

    import app.bench as bench

    monkeypatch.setattr(bench, "build_services", lambda config: make_services(prefetch_ahead=0))
    out = bench.run(repeats=3, playback_s=0.5)
    assert out["switch_uncached_ms"] > out["switch_cached_ms"] > 0
    assert out["switch_uncached_ms"] >= out["switch_uncached_first_image_ms"] > 0
    assert set(out["profile_uncached_ms"]) >= {"grid", "inference", "analysis", "viewer_redraw"}
    assert out["repeats"] == 3 and out["untrained"] is True
    assert out["reference"]["uncached_ms"] == 150.0
    assert out["runtime"] == "pytorch-eager" and out["precision"] in ("fp32", "bf16")
    assert out["reference_runtime_flow"]["reference_ms"] > 0
    # the network in stages: the first image waits for the forward flow only
    assert out["reference_runtime_flow"]["served_forward_first_jump_ms"] > 0
    assert out["step_uncached_first_image_ms"] > 0
    assert out["profile_step_uncached_ms"]["inference_backward"] > 0
    assert set(out["playback"]) == {"fps_5", "fps_10"}


@pytest.mark.slow
def test_bench_shutdown_runs_the_reference_beside(monkeypatch):
    """One run each: ours answers the polls (200, no traceback), the reference cuts them."""
    import app.bench_shutdown as bench

    out = bench.run(repeats=1)
    assert out["flowviz"]["poll_status"] == ["200"] and not out["flowviz"]["traceback"]
    assert out["reference"]["poll_status"] == ["500"] and out["reference"]["traceback"]
    assert out["flowviz"]["returncodes"] == [0] and out["ratio"] > 0


SERVE_SCRIPT = r"""
import dataclasses, sys
sys.path.insert(0, {fixtures!r})
from appfixtures import make_services
from app.server import serve
services = make_services()
config = dataclasses.replace(services.state.config, port={port}, viser_port={viser_port})
sys.exit(serve(services, config, end_process=True))  # as flowviz serve
"""


def test_ctrl_c_stops_both_servers_cleanly(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    port, viser_port = free_port(), free_port()
    script = SERVE_SCRIPT.format(
        fixtures=str(Path(__file__).parent), port=port, viser_port=viser_port
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=root,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        else:
            raise AssertionError("server did not come up")
        assert httpx.get(f"http://127.0.0.1:{viser_port}/", timeout=5).status_code == 200
        base = f"http://127.0.0.1:{port}"
        version = httpx.get(f"{base}/api/current", timeout=5).json()["version"]
        cursor = httpx.get(f"{base}/api/changes", timeout=5).json()["cursor"]
        answers: dict[str, httpx.Response] = {}

        def wait_for(name: str, url: str) -> None:
            answers[name] = httpx.get(url, timeout=40)

        polls = [  # an open page waiting for a change: the change feed, and the frame's
            threading.Thread(
                target=wait_for, args=("changes", f"{base}/api/changes?after={cursor}&timeout=30")
            ),
            threading.Thread(
                target=wait_for, args=("current", f"{base}/api/current?after={version}&timeout=30")
            ),
        ]
        for poll in polls:
            poll.start()
        time.sleep(0.5)
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        print(f"exit {time.monotonic() - t0:.2f} s after SIGINT")  # measured, not asserted
        for poll in polls:
            poll.join(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the polls were ended, not cut: a normal answer each, the feed saying it is closing
    assert answers["changes"].status_code == 200 and answers["changes"].json()["closing"]
    assert answers["current"].status_code == 200
    assert "Traceback" not in err and "CancelledError" not in err, err[-2000:]
    assert proc.returncode == 0, err[-2000:]
    assert f"http://127.0.0.1:{port}/" in err and f"http://127.0.0.1:{viser_port}/" in err
    assert "flowviz: stopped" in err
    for p in (port, viser_port):
        with socket.socket() as s:
            s.setsockopt(
                socket.SOL_SOCKET, socket.SO_REUSEADDR, 1
            )  # TIME_WAIT is fine, a listener is not
            s.bind(("127.0.0.1", p))
            s.listen()


def _swallow(fn) -> None:
    try:
        fn()
    except httpx.HTTPError:
        pass


def test_a_token_server_prints_it_in_both_urls_and_requires_it(services, state):
    config = dataclasses.replace(
        state.config, port=free_port(), viser_port=free_port(), token="tok-123"
    )
    server = AppServer(services, config)
    server.start()
    try:
        page, viewer = server.urls
        assert page.endswith("/?token=tok-123") and viewer.endswith(f":{server.viewer_port}/")
        base = page.split("?")[0]
        assert httpx.get(base + "api/health", timeout=10).status_code == 401
        with httpx.Client(timeout=10) as c:
            assert c.get(page).status_code == 200  # sets the cookie
            assert c.get(base + "api/health").status_code == 200
        assert server.viser_guarded
    finally:
        server.stop()
