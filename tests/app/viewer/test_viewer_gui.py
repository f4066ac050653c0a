"""The viser GUI driven from Python: setting a handle's value runs its callbacks."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
import viser

from app.viewer.viewer import Viewer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def viewer(services):
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    v = Viewer(services, server, start_thread=False)
    yield v
    v.close()
    server.stop()


def test_frame_slider_sets_the_shared_frame(viewer, state):
    viewer.gui.frame_slider.value = 4
    assert state.current.frame == 4


def test_state_changes_are_written_back_without_echo(viewer, state):
    seen = []
    state.subscribe(lambda e: seen.append(e.kind))
    state.set_current(frame=2)  # from the page / the API
    viewer.apply({"current"})
    assert viewer.gui.frame_slider.value == 2
    assert seen == ["current"]  # writing the slider did not set the frame again


def test_step_buttons_and_play(viewer, state):
    state.set_current(frame=2)
    viewer.gui.step_buttons.value = "Next >"
    assert state.current.frame == 3
    viewer.gui.step_buttons.value = "< Prev"
    assert state.current.frame == 2
    viewer.gui.play_button.value = True  # a click
    assert state.current.playing
    viewer.gui.play_button.value = True
    assert not state.current.playing


def test_loss_weight_sliders_and_blur(viewer, state):
    assert set(viewer.gui.weight_sliders) == set(state.loss_weights())
    from app.viewer.gui import LOG_WEIGHT_MIN, slider_to_weight, weight_to_slider

    viewer.gui.weight_sliders["w_motion"].value = math.log10(2.5)  # log10 sliders
    assert state.loss_weights()["w_motion"] == pytest.approx(2.5)
    viewer.gui.weight_sliders["w_spatial"].value = LOG_WEIGHT_MIN  # far left = off
    assert state.loss_weights()["w_spatial"] == 0.0
    for w in (0.003, 1.0, 10.0):
        assert slider_to_weight(weight_to_slider(w)) == pytest.approx(w)
    viewer.gui.sigma_slider.value = 1.2
    assert state.finetune_settings.sigma_cells == pytest.approx(1.2)


def test_redraw_fills_images_and_numbers(viewer, state):
    state.set_current(frame=3)
    viewer.apply({"current", "scene"})
    img = viewer.gui.images["scene_flow"]
    assert img.visible and img.image.shape == (200, 200, 3)
    assert "pair (2, 3)" in viewer.gui.numbers.content and "total" in viewer.gui.numbers.content
    assert viewer.scene.drawn_frame == 3
    first = viewer.gui.images["count"].image.copy()
    state.set_current(frame=5)
    viewer.apply({"current", "scene"})
    assert not np.array_equal(first, viewer.gui.images["count"].image)


def test_frame_zero_draws_the_scan_without_a_pair(viewer, state):
    state.set_current(frame=0)
    viewer.apply({"current", "scene"})
    assert viewer.scene.drawn_frame == 0 and "no pair" in viewer.gui.numbers.content


def test_finetune_button_runs_a_job_and_the_panel_shows_it(viewer, state):
    import time

    viewer.gui.ft_steps.value = 2
    viewer.gui.ft_button.value = True
    job = state.jobs.latest()
    assert job is not None
    deadline = time.monotonic() + 120
    while not state.job(job.id).finished and time.monotonic() < deadline:
        time.sleep(0.05)
    job = state.job(job.id)
    assert job.state == "done" and job.settings.steps == 2
    viewer.apply({"model"}, {job.id})
    assert "before" in viewer.gui.ft_terms.content and "done" in viewer.gui.ft_terms.content
    assert len(viewer.gui.ft_curve.data[0]) == 3  # step 0 (before) and two steps
    viewer.gui.reset_button.value = True
    assert not state.model_info().finetuned


def test_save_as_refuses_to_overwrite_and_says_so(viewer, state, tmp_path):
    viewer.gui.save_path.value = "a.pt"
    viewer.gui.save_button.value = True
    assert (tmp_path / "a.pt").is_file()
    viewer.gui.save_button.value = True
    assert "refused" in viewer.gui.model_line.content


def test_background_thread_follows_the_state(services, state):
    import time

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    v = Viewer(services, server)
    try:
        state.set_current(frame=4)
        deadline = time.monotonic() + 60
        while (
            v.scene.drawn_frame != 4 or v.gui.frame_slider.value != 4
        ) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert v.scene.drawn_frame == 4 and v.gui.frame_slider.value == 4
    finally:
        v.close()
        server.stop()


def test_box_labels_follow_their_tracks_across_frames(viewer, state):
    for frame in (3, 1, 4):
        state.set_current(frame=frame)
        viewer.apply({"current", "scene"})
        boxes = state.pair("09", frame).result.boxes_current
        labels = viewer.scene._labels
        assert set(labels) == {
            f"{c}-{int(t)}" for c, t in zip(boxes.cls, boxes.track_id, strict=True) if t >= 0
        }
        for k in range(len(boxes)):
            label = labels[f"{boxes.cls[k]}-{int(boxes.track_id[k])}"]
            assert label.text == f"{boxes.cls[k]} {int(boxes.track_id[k])}"
            np.testing.assert_allclose(label.position[:2], boxes.centre_lidar[k, :2])


def test_the_point_colours_have_a_legend(viewer):
    from app.viewer.geometry import MOVING_RGB, STATIC_RGB

    text = viewer.gui.point_legend.content
    for rgb in (MOVING_RGB, STATIC_RGB):
        assert "#{:02x}{:02x}{:02x}".format(*rgb) in text
    assert "moving" in text and "static" in text and "height" in text


def test_a_frame_change_updates_the_scene_nodes_in_place(viewer, state):
    """The scan, ground, arrows and boxes keep their nodes across frames (updated, not
    created again) and carry the new frame's buffers; a pair without boxes hides them."""
    state.set_current(frame=2)
    viewer.redraw()
    nodes = dict(viewer.scene._nodes)
    assert {"/scan", "/ground", "/flow_arrows", "/boxes/current"} <= set(nodes)
    scan_2 = np.array(nodes["/scan"].points)
    state.set_current(frame=5)
    viewer.redraw()
    assert viewer.scene.drawn_frame == 5
    assert all(viewer.scene._nodes[k] is v for k, v in nodes.items())
    scan_5 = np.array(viewer.scene._nodes["/scan"].points)
    expected, _ = viewer._scan(state.current.seq, 5, state.pair(state.current.seq, 5), "height")
    np.testing.assert_array_equal(scan_5, expected)
    assert scan_5.shape != scan_2.shape or not np.array_equal(scan_5, scan_2)
    viewer.scene._draw_boxes(None)  # no pair: every box set hidden, not removed
    assert all(not viewer.scene._nodes[f"/boxes/{k}"].visible for k in ("last", "current"))


def test_view_thumbnails_are_encoded_once_per_result(viewer, state, monkeypatch):
    """Each panel image carries its thumbnail's JPEG, which decodes to the thumbnail's
    pixels; going back to a frame sends the memoised bytes without encoding again."""
    import cv2
    import viser._gui_handles

    state.set_current(frame=2)
    viewer.redraw()
    handle, thumb = viewer.gui.images["scene_flow"], viewer.gui._shown["scene_flow"]
    assert handle._impl.props._format == "jpeg" and handle._impl.props._data == thumb.jpeg
    np.testing.assert_array_equal(handle.image, thumb.rgb)
    decoded = cv2.imdecode(np.frombuffer(thumb.jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert decoded.shape == thumb.rgb.shape
    assert np.abs(decoded.astype(int) - thumb.rgb.astype(int)).mean() < 3.0  # JPEG at 75
    state.set_current(frame=5)
    viewer.redraw()
    assert viewer.gui.images["scene_flow"]._impl.props._data != thumb.jpeg

    def encode(*args, **kwargs):
        raise AssertionError("a view thumbnail was encoded again")

    monkeypatch.setattr(viser._gui_handles, "_encode_image_binary", encode)
    monkeypatch.setattr(viser._scene_api, "_encode_image_binary", encode)  # the ground's
    state.set_current(frame=2)
    viewer.redraw()
    assert viewer.gui.images["scene_flow"]._impl.props._data == thumb.jpeg
    ground = viewer.scene._nodes["/ground"]
    assert ground.visible and ground._impl.props._format == "jpeg"
    view = viewer.gui.scene_options().ground_view
    np.testing.assert_array_equal(ground.image, state.view_rgb(state.pair("09", 2), view))


def test_encode_jpeg_checks_its_input_and_shares_read_only_pixels():
    from app.viewer.encoded import encode_jpeg

    rgb = np.zeros((8, 8, 3), np.uint8)
    image = encode_jpeg(rgb, quality=75)
    assert not image.rgb.flags.writeable and rgb.flags.writeable  # the caller's stays
    assert image.nbytes == rgb.nbytes + len(image.jpeg) and image.jpeg[:2] == b"\xff\xd8"
    for bad in (np.zeros((8, 8), np.uint8), np.zeros((8, 8, 4), np.uint8)):
        with pytest.raises(ValueError, match="RGB"):
            encode_jpeg(bad, quality=75)


def test_box_labels_reuse_hidden_nodes(viewer):
    """A track that leaves hides its label, and a new track takes a hidden node with its own
    text: the label nodes never outnumber the most tracks shown at once."""
    from types import SimpleNamespace

    from flowcore.frame import Boxes

    def pair(tracks):
        k = len(tracks)
        boxes = Boxes(
            np.array([[5.0 * t, 1.0, 0.0] for t in tracks]), np.tile([4.0, 2.0, 1.5], (k, 1)),
            np.zeros(k), np.array(tracks, np.int64), np.array(["Car"] * k),
        )  # fmt: skip
        return SimpleNamespace(boxes_last=boxes, boxes_current=boxes, boxes_propagated=boxes)

    scene = viewer.scene
    for tracks, nodes in (([1, 2, 3], 3), ([3, 4], 3), ([5, 6, 7, 8], 4), ([2], 4)):
        scene._draw_boxes(pair(tracks))
        assert set(scene._labels) == {f"Car-{t}" for t in tracks}
        for t in tracks:
            label = scene._labels[f"Car-{t}"]
            assert label.visible and label.text == f"Car {t}"
            np.testing.assert_allclose(label.position, [5.0 * t, 1.0, 1.05])
        assert not any(label.visible for label in scene._spare_labels)
        assert len(scene._labels) + len(scene._spare_labels) == nodes
    scene._draw_boxes(None)
    assert not scene._labels and not any(label.visible for label in scene._spare_labels)
