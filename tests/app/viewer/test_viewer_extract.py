"""The viewer's Extraction panel: colour the scan and the grid by extraction level."""

from __future__ import annotations

import socket

import numpy as np
import pytest
import viser

from app.viewer.viewer import Viewer
from flowcore.extract.render import LEVEL_0_RGB


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def viewer(services):
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    v = Viewer(services, server, start_thread=False)
    yield v
    v.close()
    server.stop()


def _scan_for(viewer, colouring: str):
    hits = [v for k, v in viewer._scans.items() if k[2] == colouring]
    assert len(hits) == 1, list(viewer._scans)
    return hits[0]


def test_extraction_panel_colours_the_scan_by_level(viewer, state):
    state.set_current(frame=2)
    gui = viewer.gui
    gui.extract_flow.value = "dis"
    gui.extract_depth.value = 3
    gui.extract_on.value = True
    opts = gui.scene_options()
    assert (opts.extract_levels, opts.extract_depth, opts.extract_flow) == (True, 3, "dis")
    viewer.apply({"current", "scene"})
    assert "| level |" in gui.extract_info.content
    xyz, rgb = _scan_for(viewer, "levels:dis:occupied:3")
    assert rgb.shape == xyz.shape and rgb.dtype == np.uint8
    assert (rgb == LEVEL_0_RGB).all(axis=1).any()  # the static world is level 0's grey
    # the same extraction as the REST API's, memoised on the pair
    body = {"frame": 2, "flow": "dis", "depth": 3}
    from fastapi.testclient import TestClient

    from app.main import create_app

    with TestClient(
        create_app(viewer.services, viewer_port=None), base_url="http://127.0.0.1"
    ) as client:
        levels = client.post("/api/extract", json=body).json()["levels"]
    assert f"`{levels[0]['colour']}`" in gui.extract_info.content


def test_extraction_panel_says_why_when_it_cannot_extract(viewer, state):
    state.set_current(frame=2)
    viewer.gui.extract_flow.value = "gt"  # the app tests' street has no ground truth
    viewer.gui.extract_on.value = True
    viewer.apply({"current", "scene"})
    assert "not done" in viewer.gui.extract_info.content
    assert "ground truth" in viewer.gui.extract_info.content
    _scan_for(viewer, "height")  # fell back to the plain colouring
