"""The viser 3D scene: scan, textured grid, flow arrows, trajectories, ego axes, boxes.

Everything is drawn in the current frame's lidar frame (see :mod:`app.viewer.geometry` for
why); nodes live under fixed names and a frame change updates their buffers in place (one
batch of messages; clients joining later get the latest scene). Creating a node again
instead cost a third of a redraw (viser builds each new handle's property table from
type hints: docs/app.md, "The cached switch").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from app.state import TrajectoryView
from app.viewer import geometry as g
from app.viewer.encoded import EncodedImage, show_encoded
from flowcore.conventions import invert_se3
from flowcore.frame import Boxes, Frame
from flowcore.pipeline import PairResult

GROUND_JPEG_QUALITY = 90  # the grid texture under the scan (sharper than the 75 of the thumbnails)
BOX_COLOURS = {"last": (40, 110, 255), "current": (255, 40, 40), "propagated": (40, 220, 90)}
ESTIMATED_RGB = (255, 170, 0)
REFERENCE_RGB = (235, 235, 235)
KISS_ICP_RGB = (77, 171, 247)  # without reference poses: KISS-ICP's odometry, as on the page
POINT_COLOURINGS = ("height", "motion mask")
GROUND_Z_KEPT = 8  # results whose ground height is kept (scrubbing back and forth)


@dataclass(frozen=True)
class SceneOptions:
    point_colour: str = "height"
    ground_view: str = "max_height"
    show_arrows: bool = True
    point_size: float = 0.06
    # the Extraction panel: colour scan and grid by extraction level instead
    extract_levels: bool = False
    extract_depth: int = 2
    extract_flow: str = "dis"
    extract_cells: str = "occupied"


def scan_layer(
    frame: Frame,
    result: PairResult | None,
    point_colour: str,
    *,
    level_map_2: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The scan as drawn: subsampled float32 points and their colours (height or motion
    mask; by extraction level when ``level_map_2``, the levels on frame 2's grid, is given)."""
    xyz = g.scan_points(frame.points_lidar)
    if level_map_2 is not None and result is not None:
        return xyz, g.level_colours(xyz, level_map_2, result.spec)
    if point_colour == "motion mask" and result is not None:
        return xyz, g.motion_colours(xyz, result.motion_mask, result.spec)
    return xyz, g.height_colours(xyz)


class SceneView:
    def __init__(self, server: viser.ViserServer):
        self.server = server
        self.scene = server.scene
        self.scene.set_up_direction("+z")
        # Behind and above the car, looking ahead: the street runs away from the viewer.
        server.initial_camera.position = (-22.0, 0.0, 18.0)
        server.initial_camera.look_at = (8.0, 0.0, -1.5)
        self.scene.add_frame("/ego", axes_length=2.0, axes_radius=0.08)
        # the box labels shown, by track ("Car-3"), and hidden ones kept for new tracks
        self._labels: dict[str, viser.LabelHandle] = {}
        self._spare_labels: list[viser.LabelHandle] = []
        # the line-segment, point-cloud and image nodes by path, updated in place
        self._nodes: dict[str, object] = {}
        # the ground height of the last few results: (result, z), newest last
        self._ground_z_of: list[tuple[PairResult, float]] = []
        self.drawn_frame: int | None = None

    def _lines(self, path: str, segs: np.ndarray, colours, *, thickness: float = 3.0) -> None:
        """Line segments (N, 2, 3) at ``path`` with colours (N, 2, 3) or one RGB; N = 0
        hides the node."""
        node = self._nodes.get(path)
        if len(segs) == 0:
            if node is not None:
                node.visible = False
            else:  # viser wants at least one segment: an invisible stub
                self._nodes[path] = self.scene.add_line_segments(
                    path,
                    np.zeros((1, 2, 3), np.float32),
                    (0, 0, 0),
                    thickness=thickness,
                    thickness_units="screen",
                    visible=False,
                )
            return
        if node is None:
            self._nodes[path] = self.scene.add_line_segments(
                path, segs, colours, thickness=thickness, thickness_units="screen"
            )
            return
        node.points = np.asarray(segs, dtype=np.float32)
        node.colors = np.asarray(colours, dtype=np.uint8)
        node.visible = True

    def draw(
        self,
        index: int,
        scan: tuple[np.ndarray, np.ndarray],
        result: PairResult | None,
        ground: EncodedImage | None,
        trajectory: TrajectoryView | None,
        options: SceneOptions,
    ) -> None:
        """Draw frame ``index``: ``scan`` = (M, 3) float32 points and (M, 3) uint8 colours
        (:func:`scan_layer`), ``ground`` the grid texture, encoded (None without a pair)."""
        with self.server.atomic():
            xyz, rgb = scan
            cloud = self._nodes.get("/scan")
            if cloud is None:
                self._nodes["/scan"] = self.scene.add_point_cloud(
                    "/scan",
                    xyz,
                    rgb,
                    point_size=options.point_size,
                    precision="float32",
                    point_shape="circle",
                )
            else:
                cloud.points = np.asarray(xyz, dtype=np.float32)
                cloud.colors = np.asarray(rgb, dtype=np.uint8)
                cloud.point_size = options.point_size
            self._draw_ground(result, ground)
            self._draw_arrows(result, options)
            self._draw_trajectories(index, trajectory)
            self._draw_boxes(result)
        self.drawn_frame = index

    def _ground_z(self, result: PairResult) -> float:
        """The median ground height under frame 2 (m, lidar frame), once per result."""
        for seen, value in self._ground_z_of:
            if seen is result:
                return value
        z = result.grid_2.ground_z_lidar
        finite = z[np.isfinite(z)]
        value = float(np.median(finite)) if finite.size else -1.73
        self._ground_z_of = [*self._ground_z_of[-(GROUND_Z_KEPT - 1) :], (result, value)]
        return value

    def _draw_ground(self, result: PairResult | None, image: EncodedImage | None) -> None:
        node = self._nodes.get("/ground")
        if result is None or image is None:
            if node is not None:
                node.visible = False
            return
        extent = result.spec.extent_m
        position = (0.0, 0.0, self._ground_z(result) - 0.05)
        if node is None or (node.render_width, node.render_height) != (extent, extent):
            if node is not None:
                node.remove()
            self._nodes["/ground"] = self.scene.add_image(
                "/ground",
                image.rgb,
                render_width=extent,
                render_height=extent,
                format="jpeg",
                jpeg_quality=GROUND_JPEG_QUALITY,
                wxyz=g.wxyz_from_R(g.R_LIDAR_FROM_IMAGE_PLANE),
                position=position,
                cast_shadow=False,
                receive_shadow=False,
            )
            return
        show_encoded(node, image)
        node.position = position
        if not node.visible:
            node.visible = True

    def _draw_arrows(self, result: PairResult | None, options: SceneOptions) -> None:
        if result is None or not options.show_arrows:
            segs, cols = np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
        else:
            segs, cols = g.flow_arrows(result, z_m=self._ground_z(result) + 0.3)
        self._lines("/flow_arrows", segs, cols, thickness=3.0)

    def _draw_trajectories(self, index: int, trajectory: TrajectoryView | None) -> None:
        if trajectory is None:
            return
        est, ref = trajectory.estimated, trajectory.reference
        # The anchor: the current frame's pose in frame 0's lidar frame, the reference where
        # there is one (then the estimate's drift shows as a gap), else the estimate's own.
        if ref is not None and index < len(ref.frames):
            T_lidar0_from_current = ref.T_lidar0_from_lidar[index]
        elif index < len(est.frames):
            T_lidar0_from_current = est.T_lidar0_from_lidar[index]
        else:
            T_lidar0_from_current = est.T_lidar0_from_lidar[-1]
        T_current_from_lidar0 = invert_se3(T_lidar0_from_current)
        for name, track, rgb in (
            ("estimated", est, ESTIMATED_RGB),
            ("reference", ref, REFERENCE_RGB),
            ("kiss_icp", trajectory.kiss_icp, KISS_ICP_RGB),
        ):
            path = f"/trajectory/{name}"
            if track is None or len(track.frames) < 2:
                self._lines(path, np.zeros((0, 2, 3), np.float32), rgb)
                continue
            pts = g.to_frame(T_current_from_lidar0, track.positions)
            self._lines(path, g.polyline(pts), rgb, thickness=4.0)
        if len(est.frames) >= 1:
            every = max(1, len(est.frames) // 40)
            T = T_current_from_lidar0 @ est.T_lidar0_from_lidar[::every]
            wxyzs = np.stack([g.wxyz_from_R(Ti[:3, :3]) for Ti in T]).astype(np.float32)
            positions = T[:, :3, 3].astype(np.float32)
            axes = self._nodes.get("/trajectory/estimated_axes")
            if axes is None:
                self._nodes["/trajectory/estimated_axes"] = self.scene.add_batched_axes(
                    "/trajectory/estimated_axes",
                    batched_wxyzs=wxyzs,
                    batched_positions=positions,
                    axes_length=1.0,
                    axes_radius=0.05,
                )
            else:
                axes.batched_wxyzs = wxyzs
                axes.batched_positions = positions

    def _draw_boxes(self, result: PairResult | None) -> None:
        sets: dict[str, Boxes] = (
            {"last": Boxes.empty(), "current": Boxes.empty(), "propagated": Boxes.empty()}
            if result is None
            else {
                "last": result.boxes_last,
                "current": result.boxes_current,
                "propagated": result.boxes_propagated,
            }
        )
        for name, boxes in sets.items():
            self._lines(f"/boxes/{name}", g.box_segments(boxes), BOX_COLOURS[name], thickness=2.5)
        # One label node per track id, moved while the track stays in view. A track that
        # leaves hides its node, and a new track takes a hidden one with its own text:
        # setting a node's text and position is cheaper than creating a node (viser builds
        # each new handle's property table from type hints; about 1 ms a label).
        current = sets["current"]
        wanted: dict[str, tuple[str, np.ndarray]] = {}
        for k in range(len(current)):
            if current.track_id[k] < 0:
                continue
            top = current.centre_lidar[k] + np.array([0.0, 0.0, 0.5 * current.size_lwh[k, 2] + 0.3])
            wanted[f"{current.cls[k]}-{int(current.track_id[k])}"] = (
                f"{current.cls[k]} {int(current.track_id[k])}",
                top,
            )
        for key in list(self._labels):
            if key not in wanted:
                label = self._labels.pop(key)
                label.visible = False
                self._spare_labels.append(label)
        for key, (text, top) in wanted.items():
            label = self._labels.get(key)
            if label is None and self._spare_labels:
                label = self._labels[key] = self._spare_labels.pop()
                label.text = text
                label.visible = True
            if label is None:
                self._labels[key] = self.scene.add_label(
                    f"/boxes/labels/{len(self._labels) + len(self._spare_labels)}",
                    text,
                    position=top,
                )
            else:
                label.position = top
