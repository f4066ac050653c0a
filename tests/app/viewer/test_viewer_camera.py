"""The viewer's Camera tab on twin 09: off by default, then the current frame's camera views."""

from __future__ import annotations

import socket

import numpy as np
import pytest
import viser
from appfixtures import make_camera_checkpoint, make_twin_services

from app.viewer.camera_panel import CAMERA_THUMB_WIDTH
from app.viewer.viewer import Viewer


def _viewer_on(services) -> tuple[Viewer, viser.ViserServer]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    return Viewer(services, server, start_thread=False), server


@pytest.fixture(scope="module")
def twin_viewer():
    services = make_twin_services()
    viewer, server = _viewer_on(services)
    yield viewer, services.state
    viewer.close()
    server.stop()
    services.close()


def test_camera_tab_is_off_until_ticked(twin_viewer):
    viewer, state = twin_viewer
    assert tuple(viewer.gui.camera.flow.options) == ("dis", "gt")  # no camera network
    assert viewer.gui.camera.flow.value == "dis"
    state.set_current(frame=3)
    viewer.apply({"current", "scene"})
    panel = viewer.gui.camera
    assert not any(h.visible for h in panel.images.values())
    assert viewer.services.camera._cache.stats().entries == 0  # nothing computed while off


def test_camera_tab_shows_the_current_pair(twin_viewer):
    viewer, state = twin_viewer
    panel = viewer.gui.camera
    state.set_current(frame=3)
    panel.enabled.value = True
    viewer.apply({"current", "scene"})
    assert all(h.visible for h in panel.images.values())
    assert "pair (2, 3)" in panel.info.content
    thumb = panel.images["image"].image
    assert thumb.shape == (round(188 * CAMERA_THUMB_WIDTH / 621), CAMERA_THUMB_WIDTH, 3)
    flow_dis = panel.images["optical_flow"].image
    panel.flow.value = "gt"
    viewer.apply({"scene"})
    assert "flow **gt**" in panel.info.content
    assert not np.array_equal(panel.images["optical_flow"].image, flow_dis)


def test_camera_tab_offers_the_camera_network(tmp_path):
    """With a camera network the tab offers model first and shows it by default."""
    services = make_twin_services(camera_checkpoint=make_camera_checkpoint(tmp_path / "camera.pt"))
    state = services.state
    viewer, server = _viewer_on(services)
    try:
        panel = viewer.gui.camera
        assert tuple(panel.flow.options) == ("model", "dis", "gt")
        assert panel.flow.value == "model"
        state.set_current(frame=3)
        panel.enabled.value = True
        viewer.apply({"current", "scene"})
        assert all(h.visible for h in panel.images.values())
        assert "flow **model**" in panel.info.content and "learned" in panel.info.content
        mask = panel.images["motion_mask"].image
        assert mask.shape == (round(188 * CAMERA_THUMB_WIDTH / 621), CAMERA_THUMB_WIDTH, 3)
    finally:
        viewer.close()
        server.stop()
        services.close()


def test_camera_tab_says_why_at_frame_0(twin_viewer):
    viewer, state = twin_viewer
    viewer.gui.camera.enabled.value = True
    state.set_current(frame=0)
    viewer.apply({"current", "scene"})
    assert "no previous frame" in viewer.gui.camera.info.content
    assert not any(h.visible for h in viewer.gui.camera.images.values())


def test_street_without_camera_says_so(services, state):
    viewer, server = _viewer_on(services)
    try:
        viewer.gui.camera.enabled.value = True
        state.set_current(frame=2)
        viewer.apply({"current", "scene"})
        assert "no camera images" in viewer.gui.camera.info.content
    finally:
        viewer.close()
        server.stop()
