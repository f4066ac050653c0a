"""Issue 18: the viser websocket refuses a foreign Origin, a foreign Host and a missing token."""

from __future__ import annotations

import pytest
import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app import viser_guard
from app.security import GuardPolicy

pytestmark = pytest.mark.skipif(not viser_guard.supported(), reason="viser version unchecked")


@pytest.fixture
def viewer():
    def start(policy: GuardPolicy):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        server.scene.add_frame("/marker")  # a persistent message every client gets
        viser_guard.install(server, policy, server.get_port())
        started.append(server)
        return server.get_port()

    started: list = []
    yield start
    for s in started:
        s.stop()


def _first_message(port: int, *, path: str = "/", **headers):
    """The first message the viewer sends, or the close code when it refuses."""
    extra = {k.replace("_", "-"): v for k, v in headers.items()}
    host = extra.pop("Host", None)
    kwargs = {"additional_headers": extra, "subprotocols": [f"viser-v{viser.__version__}"]}
    if "Origin" in extra:
        kwargs["origin"] = extra.pop("Origin")
    uri = f"ws://127.0.0.1:{port}{path}"
    if host is not None:
        kwargs["additional_headers"]["Host"] = host
    with connect(uri, open_timeout=10, **kwargs) as ws:
        try:
            return ("message", ws.recv(timeout=10))
        except ConnectionClosed as exc:
            return ("closed", exc.rcvd.code if exc.rcvd else None)


def test_a_foreign_origin_gets_no_scene(viewer):
    port = viewer(GuardPolicy.for_bind("127.0.0.1"))
    assert _first_message(port, Origin="http://evil.example") == ("closed", 1008)
    assert _first_message(port, Origin=f"http://127.0.0.1:{port}")[0] == "message"
    assert _first_message(port)[0] == "message"  # no Origin: a non-browser client


def test_a_foreign_host_gets_no_scene(viewer):
    port = viewer(GuardPolicy.for_bind("127.0.0.1"))
    assert _first_message(port, Host=f"attacker.example:{port}") == ("closed", 1008)


def test_the_token_is_required_beyond_loopback(viewer):
    port = viewer(GuardPolicy.for_bind("0.0.0.0", token="tok"))
    assert _first_message(port) == ("closed", 1008)
    assert _first_message(port, path="/?token=bad") == ("closed", 1008)
    assert _first_message(port, path="/?token=tok")[0] == "message"
    assert _first_message(port, Cookie="flowviz_token=tok")[0] == "message"
