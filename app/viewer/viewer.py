"""The viser viewer: a scene and a GUI kept in step with the shared state.

State changes (from the GUI, the page, the REST API or the player) arrive as events; the
viewer notes what needs redrawing and one worker thread redraws, always for the state as
it is by then, so a burst of slider moves costs one redraw, not one per move.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict

import viser

from app.routers.extract import extraction_views
from app.services import Services
from app.state import NoPair, StateEvent
from app.viewer.encoded import encode_jpeg
from app.viewer.gui import ViewerGui, thumbnail
from app.viewer.scene import GROUND_JPEG_QUALITY, SceneView, scan_layer
from app.views import available_views
from flowcore.conventions import invert_se3
from flowcore.errors import FlowvizError
from flowcore.extract.render import level_map_to_rgb

log = logging.getLogger("flowviz.app")
BUSY_AFTER_S = 1.0  # show the busy bar for redraws longer than this
SCAN_CACHE_ENTRIES = 8  # drawn scans kept (float32 points + colours, ~1.2 MB each)


class Viewer:
    def __init__(self, services: Services, server: viser.ViserServer, *, start_thread: bool = True):
        self.services = services
        self.state = state = services.state
        self.server = server
        self.scene = SceneView(server)
        self.gui = ViewerGui(server, services, on_scene_option=lambda: self.request("scene"))
        self._cv = threading.Condition()
        self._pending: set[str] = {"scene"}
        self._jobs: set[str] = set()
        self._closed = False
        self._scans: OrderedDict = OrderedDict()
        self.redraws = 0
        self.last_redraw_ms: float | None = None
        self._unsubscribe = state.subscribe(self._on_event)
        self._thread: threading.Thread | None = None
        if start_thread:
            self._thread = threading.Thread(target=self._loop, name="flowviz-viewer", daemon=True)
            self._thread.start()

    # -- events -----------------------------------------------------------------------------------
    def _on_event(self, event: StateEvent) -> None:
        kinds = {
            "current": {"current", "scene"},
            "model": {"scene", "model"},
            "weights": {"scene", "weights"},
            "finetune_settings": {"weights"},
            "job": {"job"},
            "work": set(),  # trajectory progress: the tracks are redrawn with the next frame
        }[event.kind]
        with self._cv:
            self._pending |= kinds
            if event.job_id is not None:
                self._jobs.add(event.job_id)
            self._cv.notify()

    def request(self, *kinds: str) -> None:
        with self._cv:
            self._pending |= set(kinds)
            self._cv.notify()

    def close(self) -> None:
        self._unsubscribe()
        with self._cv:
            self._closed = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=10.0)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                pending, self._pending = self._pending, set()
                jobs, self._jobs = self._jobs, set()
            try:
                self.apply(pending, jobs)
            except Exception:
                log.exception("viewer redraw failed")

    # -- drawing ----------------------------------------------------------------------------------
    def apply(self, pending: set[str], jobs: set[str] = frozenset()) -> None:
        """Bring the viewer up to date with the state (synchronously; the worker calls this)."""
        gui = self.gui
        if "current" in pending:
            gui.sync_current()
        if "weights" in pending:
            gui.sync_weights()
        if "model" in pending:
            gui.sync_model()
        for job_id in sorted(jobs):
            job = self.state.job(job_id)
            if job is not None:
                gui.show_job(job)
                if job.state == "running" and job.steps_done == 0:
                    gui.notify(
                        "Finetuning",
                        f"{job.settings.steps} steps on frame {job.frame}",
                        color="blue",
                    )
                elif job.finished:
                    ok = job.state == "done" and not job.error
                    gui.notify(
                        f"Finetune {job.state}",
                        job.reason or job.error or "new weights in use",
                        color="green" if ok else "red",
                    )
        if "scene" in pending:
            self.redraw()

    def _scan(self, seq: str, index: int, entry, point_colour: str, level_map_2=None):
        """The drawn scan of a frame, kept for the last few frames (scrubbing back is free).

        ``point_colour`` names the colouring; with ``level_map_2`` (the Extraction panel)
        it must name the extraction too (flow source and depth).
        """
        key = (
            seq,
            index,
            point_colour,
            None if entry is None or point_colour == "height" else entry.key,
        )
        hit = self._scans.get(key)
        if hit is None:
            frame = self.state.frame(seq, index)
            hit = scan_layer(
                frame,
                None if entry is None else entry.result,
                point_colour,
                level_map_2=level_map_2,
            )
            self._scans[key] = hit
            while len(self._scans) > SCAN_CACHE_ENTRIES:
                self._scans.popitem(last=False)
        else:
            self._scans.move_to_end(key)
        return hit

    def _extraction(self, seq: str, index: int, entry, options):
        """The Extraction panel's levels of the current pair, or None (panel off, no pair,
        or not computable: the panel then says why)."""
        if not options.extract_levels or entry is None:
            return None
        try:
            views = extraction_views(
                self.state,
                seq,
                index,
                flow=options.extract_flow,
                depth=options.extract_depth,
                cells=options.extract_cells,
            )
        except FlowvizError as exc:
            self.gui.show_extraction(None, error=str(exc))
            return None
        self.gui.show_extraction(views.record)
        return views

    def redraw(self) -> None:
        """Draw the current frame: its scan, its pair result (computed if needed), the tracks."""
        state = self.state
        t0 = time.perf_counter()
        cur = state.current
        timer = threading.Timer(BUSY_AFTER_S, lambda: self.gui.set_busy(True))
        timer.start()
        try:
            options = self.gui.scene_options()
            try:
                entry = state.pair(cur.seq, cur.frame)
            except NoPair:
                entry = None
            result = None if entry is None else entry.result
            version = state.model_version
            levels = self._extraction(cur.seq, cur.frame, entry, options)
            if levels is None:
                scan = self._scan(cur.seq, cur.frame, entry, options.point_colour)
            else:
                colouring = (
                    f"levels:{options.extract_flow}:{options.extract_cells}:{options.extract_depth}"
                )
                scan = self._scan(cur.seq, cur.frame, entry, colouring, levels.level_map_2)
            thumbnails: dict[str, object] = {}
            ground = None
            if entry is not None:
                ground = (
                    state.rendered(
                        entry,
                        f"ground:{options.ground_view}",
                        lambda: encode_jpeg(
                            state.view_rgb(entry, options.ground_view), quality=GROUND_JPEG_QUALITY
                        ),
                    )
                    if levels is None
                    else encode_jpeg(
                        level_map_to_rgb(levels.level_map_2, len(levels.record["levels"])),
                        quality=GROUND_JPEG_QUALITY,
                    )
                )
                for name in available_views(result):
                    thumbnails[name] = state.rendered(
                        entry, f"thumb:{name}", lambda n=name: thumbnail(state.view_rgb(entry, n))
                    )
            trajectory = state.trajectory(cur.seq)
            poses, _ = state.reference_poses(cur.seq)
            reference_T = None
            if poses is not None and cur.frame > 0:
                reference_T = invert_se3(poses[cur.frame]) @ poses[cur.frame - 1]
            self.scene.draw(cur.frame, scan, result, ground, trajectory, options)
            self.gui.show_result(result, thumbnails, reference_T=reference_T, model_version=version)
            self.gui.camera.update(self.services.camera, cur.seq, cur.frame)
        finally:
            timer.cancel()
            self.gui.set_busy(False)
        self.redraws += 1
        self.last_redraw_ms = 1000.0 * (time.perf_counter() - t0)
