"""The one state object the REST API and the viser viewer share, behind one lock.

It holds the current sequence and frame, the pipeline (model + settings) and its version,
the loss weights, the bounded result cache, the finetune jobs, and the threads that play
and compute ahead. ``self.lock`` guards every mutable field; it is held only for short
bookkeeping, never while the pipeline runs, a frame loads or a PNG encodes, so cached
requests never wait behind a computation. Two helpers sit outside it by design: the
compute gate (one pipeline run at a time: two would only halve each other's speed on a
small CPU) and per-entry locks for lazily rendered PNGs.

Listeners (the viewer, the player, the page's change feed) get :class:`StateEvent` after
the lock is released, in the thread that caused the change; they must hand long work to
their own threads.

This module is the bottom of the app's layering: routes -> services (:mod:`app.services`:
the camera store, the player, the prefetcher, the finetuner) -> this plain state. It
imports no service; services receive it and listen to it.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from typing import Literal

import numpy as np
import torch

from app.analysis_queue import AnalysisQueue
from app.cache import CacheStats, LruCache
from app.catalogue import Catalogue
from app.config import ServeConfig
from app.jobs import FinetuneJob, FinetuneSettings, JobRegistry
from app.model_store import ModelStore
from app.results import CachedPair, PairEntry, ResultKey, analysis_settings
from app.trajectory import KissTrack, Track, estimated_track, first_missing, reference_track
from app.views import FLOW_ONLY_VIEWS, render_flow_view, render_view
from app.work import LEASE_S, WorkJob, WorkQueue
from flowcore.camera.network import CameraNetwork
from flowcore.errors import FlowvizError
from flowcore.frame import Frame, Sequence
from flowcore.grid import GridMap
from flowcore.losses import LossConfig
from flowcore.model.runtime import weights_sha256
from flowcore.pipeline import FlowPipeline, PairFlow, PairResult
from flowcore.viz import encode_png

log = logging.getLogger("flowviz.app")

LOSS_WEIGHT_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(LossConfig) if f.name.startswith("w_")
)
FRAME_CACHE_ENTRIES = 8
# background analyses waiting at most (newest first; older ones are made when asked for)
ANALYSIS_QUEUE_ENTRIES = 16
MOTION_TABLES = 8
MIN_FPS, MAX_FPS = 0.5, 30.0


class NoPair(LookupError):
    """Frame 0 has no previous frame, so no pair result."""


class FrameOutOfRange(IndexError):
    pass


@dataclass(frozen=True)
class Current:
    """What both UIs show. ``version`` grows by one on every change (long-poll cursor)."""

    seq: str
    frame: int
    playing: bool
    fps: float
    version: int


EventKind = Literal["current", "model", "weights", "job", "finetune_settings", "work"]
EVENT_KINDS: tuple[EventKind, ...] = (
    "current",
    "model",
    "weights",
    "job",
    "finetune_settings",
    "work",
)


@dataclass(frozen=True)
class StateEvent:
    """One change. ``cursor`` numbers every change of any kind (the change feed's cursor)."""

    kind: EventKind
    current: Current
    job_id: str | None = None
    cursor: int = 0


@dataclass(frozen=True)
class Changes:
    """What changed after a cursor: ``kinds`` (all kinds for a new client) up to ``cursor``;
    ``revisions`` the cursor of each kind's latest change (0: never changed)."""

    cursor: int
    kinds: tuple[EventKind, ...]
    revisions: dict[str, int]


@dataclass(frozen=True)
class ModelInfo:
    version: int
    checkpoint_path: str | None
    untrained: bool
    note: str | None
    finetuned: bool
    parameters: int
    runtime: str = "pytorch-eager"
    precision: str = "fp32"
    runtime_fallback: str | None = None


@dataclass(frozen=True)
class TrajectoryView:
    """``kiss_icp``: KISS-ICP's odometry, only for a sequence without reference poses (as
    far as the trajectory job registered it); ``kiss_icp_note`` why it is None there."""

    seq: str
    n_frames: int
    estimated: Track
    reference: Track | None
    reference_note: str | None
    computed_now: int
    complete: bool
    kiss_icp: Track | None = None
    kiss_icp_note: str | None = None


class AppState:
    def __init__(
        self,
        *,
        catalogue: Catalogue,
        pipeline: FlowPipeline,
        model_store: ModelStore,
        config: ServeConfig,
        seq: str | None = None,
        camera_network: CameraNetwork | None = None,
    ):
        self.lock = threading.RLock()
        self.config = config
        # the camera flow "model" (loaded once, never finetuned; None: dis and gt only)
        self.camera_network = camera_network
        self.catalogue = catalogue
        self.model_store = model_store
        self._base_pipeline = pipeline
        self._loss_config = pipeline.loss_config
        self._model_version = 0
        # the cache key's weights: sha256 of the served weights (the loaded ones' is kept, so
        # a Reset finds the results computed with them again)
        self._loaded_weights = weights_sha256(pipeline.model)
        self._weights = self._loaded_weights
        self._finetuned = False
        self._settings = FinetuneSettings()
        self.cache: LruCache[PairEntry] = LruCache(config.cache, PairEntry.nbytes)
        self._inflight: dict[ResultKey, Future] = {}
        # after a pair's flow: its analysis (losses, masks, fit) on one lower-priority
        # worker, newest first, resting between analyses while playing
        # (app.analysis_queue), and the next scan loaded and gridded (one thread)
        self._analyses = AnalysisQueue(
            capacity=ANALYSIS_QUEUE_ENTRIES, throttled=lambda: self._current.playing
        )
        self._grid_pool = ThreadPoolExecutor(1, thread_name_prefix="flowviz-grid")
        self._grids: OrderedDict[tuple[str, int], Future] = OrderedDict()
        self._frames: OrderedDict[tuple[str, int], Frame] = OrderedDict()
        self._motions: dict[tuple[str, str, LossConfig], dict[int, np.ndarray]] = {}
        self._reference: dict[str, tuple[np.ndarray | None, str | None]] = {}
        self._kiss: dict[str, KissTrack] = {}  # sequences without poses: KISS-ICP beside
        self.jobs = JobRegistry()
        # long work: trajectory pairs, extractions (app.work); each step is a "work" change
        self.work = WorkQueue(on_change=lambda job: self._emit("work", job_id=job.id))
        self._listeners: list[Callable[[StateEvent], None]] = []
        self._cursor = 0
        self._revisions: dict[str, int] = dict.fromkeys(EVENT_KINDS, 0)
        self._compute_gate = threading.Lock()
        self.last_compute_ms: dict[str, float] = {}
        first = seq if seq is not None else catalogue.ids()[0]
        n = len(catalogue.open(first))
        self._current = Current(first, 1 if n > 1 else 0, False, 5.0, 1)
        self._closed = threading.Event()

    # -- listeners -----------------------------------------------------------------------
    def subscribe(self, listener: Callable[[StateEvent], None]) -> Callable[[], None]:
        with self.lock:
            self._listeners.append(listener)

        def unsubscribe() -> None:
            with self.lock:
                if listener in self._listeners:
                    self._listeners.remove(listener)

        return unsubscribe

    def _emit(self, kind: EventKind, *, job_id: str | None = None) -> None:
        assert not self.lock._is_owned(), "events are sent after the lock is released"  # type: ignore[attr-defined]
        with self.lock:
            self._cursor += 1
            self._revisions[kind] = self._cursor
            event = StateEvent(kind, self._current, job_id, self._cursor)
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(event)
            except Exception:  # a broken listener must not break the request that changed state
                log.exception("state listener failed on %s", kind)

    @property
    def cursor(self) -> int:
        """The number of the latest change (any kind); a lock-free read for long-polls."""
        return self._cursor

    def changes_since(self, after: int | None) -> Changes:
        """The kinds changed after cursor ``after`` (None, or a cursor from before a server
        restart, i.e. above the current one: every kind)."""
        with self.lock:
            cursor, revisions = self._cursor, dict(self._revisions)
        if after is None or after > cursor:
            kinds = EVENT_KINDS
        else:
            kinds = tuple(k for k in EVENT_KINDS if revisions[k] > after)
        return Changes(cursor, kinds, revisions)

    @property
    def compute_gate(self) -> threading.Lock:
        """Held while the grid network runs a pair: one at a time (the camera network
        and the analyses run on their own lower-priority workers instead: app.analysis_queue)."""
        return self._compute_gate

    # -- sequences and frames --------------------------------------------------------------
    def sequence(self, seq: str) -> Sequence:
        """The opened sequence ``seq`` (UnknownSequence when not in the catalogue)."""
        return self.catalogue.open(seq)

    def check_frame(self, seq: str, index: int) -> Sequence:
        sequence = self.sequence(seq)
        if not (isinstance(index, int) and 0 <= index < len(sequence)):
            raise FrameOutOfRange(
                f"frame {index} out of range: sequence {seq!r} has frames 0..{len(sequence) - 1}"
            )
        return sequence

    def frame(self, seq: str, index: int) -> Frame:
        sequence = self.check_frame(seq, index)
        key = (seq, index)
        with self.lock:
            hit = self._frames.get(key)
            if hit is not None:
                self._frames.move_to_end(key)
                return hit
        frame = sequence.frame(index)
        with self.lock:
            self._frames[key] = frame
            while len(self._frames) > FRAME_CACHE_ENTRIES:
                self._frames.popitem(last=False)
        return frame

    # -- current frame ---------------------------------------------------------------------
    @property
    def current(self) -> Current:
        return self._current  # an immutable snapshot; replacing the reference is atomic

    def set_current(
        self,
        *,
        seq: str | None = None,
        frame: int | None = None,
        playing: bool | None = None,
        fps: float | None = None,
    ) -> Current:
        """Change what is shown; unchanged fields keep their value. Validates everything first."""
        cur = self._current
        new_seq = cur.seq if seq is None else seq
        n = len(self.sequence(new_seq))
        if frame is None:
            new_frame = cur.frame if new_seq == cur.seq else (1 if n > 1 else 0)
        else:
            self.check_frame(new_seq, frame)
            new_frame = frame
        new_fps = cur.fps if fps is None else float(fps)
        if not (MIN_FPS <= new_fps <= MAX_FPS):
            raise ValueError(f"fps must be in [{MIN_FPS}, {MAX_FPS}], got {fps!r}")
        with self.lock:
            cur = self._current
            new_playing = cur.playing if playing is None else bool(playing)
            if (new_seq, new_frame, new_playing, new_fps) == (
                cur.seq,
                cur.frame,
                cur.playing,
                cur.fps,
            ):
                return cur
            self._current = Current(new_seq, new_frame, new_playing, new_fps, cur.version + 1)
        self._emit("current")
        return self._current

    def step(self, delta: int) -> Current:
        cur = self._current
        n = len(self.sequence(cur.seq))
        return self.set_current(frame=min(max(cur.frame + delta, 0), n - 1))

    # -- pipeline, weights, model ------------------------------------------------------------
    @property
    def loss_config(self) -> LossConfig:
        return self._loss_config

    def loss_weights(self) -> dict[str, float]:
        cfg = self._loss_config
        return {name: float(getattr(cfg, name)) for name in LOSS_WEIGHT_FIELDS}

    def set_loss_weights(self, updates: dict[str, float]) -> dict[str, float]:
        """Set some loss weights (names from :data:`LOSS_WEIGHT_FIELDS`); ValueError if invalid."""
        unknown = sorted(set(updates) - set(LOSS_WEIGHT_FIELDS))
        if unknown:
            raise ValueError(f"unknown loss weight(s) {unknown}; known: {list(LOSS_WEIGHT_FIELDS)}")
        with self.lock:
            new = replace(
                self._loss_config, **{k: float(v) for k, v in updates.items()}
            )  # validates
            changed = new != self._loss_config
            self._loss_config = new
        if changed:
            self._emit("weights")
        return self.loss_weights()

    @property
    def finetune_settings(self) -> FinetuneSettings:
        return self._settings

    def set_finetune_settings(self, **updates) -> FinetuneSettings:
        with self.lock:
            new = replace(self._settings, **updates)  # validates
            changed = new != self._settings
            self._settings = new
        if changed:
            self._emit("finetune_settings")
        return new

    def pipeline(self) -> FlowPipeline:
        """The pipeline as it computes now: the current model with the current loss weights."""
        with self.lock:
            return self._base_pipeline.with_loss_config(self._loss_config)

    @property
    def model_version(self) -> int:
        return self._model_version

    def model_info(self) -> ModelInfo:
        with self.lock:
            pipeline = self._base_pipeline
        info = pipeline.runtime_info()  # may build a runner: outside the lock
        with self.lock:
            model = self._base_pipeline.model
            origin = self.model_store.origin
            return ModelInfo(
                version=self._model_version,
                checkpoint_path=None
                if origin.checkpoint_path is None
                else str(origin.checkpoint_path),
                untrained=origin.untrained,
                note=origin.note,
                finetuned=self._finetuned,
                parameters=sum(p.numel() for p in model.parameters()),
                runtime=info["runtime"],
                precision=info["precision"],
                runtime_fallback=info.get("fallback_reason"),
            )

    def model_copy(self) -> tuple[torch.nn.Module, int]:
        """A private deep copy of the current model and the version it was taken at."""
        with self.lock:
            model, version = self._base_pipeline.model, self._model_version
        return copy.deepcopy(model), version

    def install_model(self, model: torch.nn.Module, *, based_on_version: int) -> int | None:
        """Serve ``model`` from now on, unless the model changed since ``based_on_version``
        (a Reset or another finetune): then nothing happens and None is returned."""
        model.eval()
        weights = weights_sha256(model)
        with self.lock:
            if self._model_version != based_on_version:
                return None
            self._base_pipeline = replace(self._base_pipeline, model=model)
            self._weights = weights
            self._model_version += 1
            self._finetuned = True
            version = self._model_version
        self._emit("model")
        return version

    def reset_model(self) -> int:
        """Back to the loaded weights (kept in memory since start-up)."""
        fresh = self.model_store.fresh_model()
        with self.lock:
            self._base_pipeline = replace(self._base_pipeline, model=fresh)
            self._weights = self._loaded_weights
            self._model_version += 1
            self._finetuned = False
            version = self._model_version
        self._emit("model")
        return version

    def save_model_as(self, path: str):
        """Write the current weights to a new file (never the loaded one, never over a file)."""
        with self.lock:
            model = self._base_pipeline.model
            loss = self._loss_config.to_dict()
            version = self._model_version
        origin = self.model_store.origin.checkpoint_path
        return self.model_store.save_as(
            path,
            model,
            loss_config=loss,
            finetuned_from=None if origin is None else str(origin),
            app_model_version=version,
        )

    # -- pair results -------------------------------------------------------------------------
    def _key(self, seq: str, index: int) -> ResultKey:
        return ResultKey(seq, index, self._weights, analysis_settings(self._loss_config))

    def _table_key(self, seq: str) -> tuple[str, str, LossConfig]:
        """The trajectory table of the served weights and settings (not the loss weights:
        they change no motion)."""
        return (seq, self._weights, analysis_settings(self._loss_config))

    def _seen(self, entry: PairEntry) -> CachedPair:
        return entry.seen_with(self._loss_config)

    def cached_pair(self, seq: str, index: int) -> CachedPair | None:
        with self.lock:
            hit = self.cache.peek(self._key(seq, index))
            return None if hit is None else self._seen(hit)

    def analysed(self, entry: CachedPair):
        """The pair's full result (its analysis made now if the background has not yet),
        with its motion kept for the trajectory."""
        result = entry.result
        self._after_analysis(entry.entry)
        return result

    def _after_analysis(self, entry: PairEntry, *, wait: bool = True) -> bool:
        """Keep the analysed pair's motion and its new size in the cache (analysing it
        first). ``wait=False``: False, and nothing done, where another thread is analysing
        it now (its caller waits for this queue's worker: waiting for it here would never end)."""
        result = entry.result_unless_busy(wait=wait)
        if result is None:
            return False
        with self.lock:
            if self.cache.peek(entry.key) is entry:
                self.cache.resize(entry.key)
            table = self._motions.get((entry.key.seq, entry.key.weights, entry.key.analysis))
            if table is None or entry.key.index not in table:
                self._remember_motion(entry.key.seq, entry.key, result.T_2_from_1)
            self.last_compute_ms = {**self.last_compute_ms, **result.timings_ms}
        return True

    def _analyse_later(self, entry: PairEntry) -> None:
        def job() -> None:
            try:
                if not self._after_analysis(entry, wait=False):
                    # a client's request is analysing it (on this worker, next): keep its
                    # motion once that is done
                    self._analyses.submit(entry.key, job)
            except Exception:  # shown again to whoever asks for the result
                log.exception("analysis of %s frame %d failed", entry.key.seq, entry.key.index)

        self._analyses.submit(entry.key, job)  # False once closed: nothing to do then

    def _grid_ahead(self, seq: str, index: int, pipeline: FlowPipeline) -> None:
        """Load and grid frame ``index`` in the background (while the network runs)."""
        n = len(self.sequence(seq))
        with self.lock:
            if not 0 <= index < n or (seq, index) in self._grids:
                return

            def job() -> GridMap:
                return pipeline.grids(self.frame(seq, index))

            try:
                self._grids[(seq, index)] = self._grid_pool.submit(job)
            except RuntimeError:
                return
            while len(self._grids) > FRAME_CACHE_ENTRIES:
                self._grids.popitem(last=False)

    def _grid_ready(self, seq: str, index: int) -> GridMap | None:
        """The grid of frame ``index`` if it was made ahead (waits for it if under way)."""
        with self.lock:
            fut = self._grids.pop((seq, index), None)
        if fut is None:
            return None
        try:
            return fut.result()
        except Exception:
            return None  # gridded again in the caller's thread, which raises the error

    def pair(self, seq: str, index: int) -> CachedPair:
        """The result of the pair (index-1, index), computed once and cached.

        Raises UnknownSequence, FrameOutOfRange, or NoPair for frame 0.
        """
        self.check_frame(seq, index)
        if index == 0:
            raise NoPair(
                f"frame 0 of sequence {seq!r} has no previous frame; pair results start at frame 1"
            )
        with self.lock:
            key = self._key(seq, index)
            hit = self.cache.get(key)
            if hit is not None:
                return self._seen(hit)
            fut = self._inflight.get(key)
            owner = fut is None
            if owner:
                fut = Future()
                self._inflight[key] = fut
                pipeline = self._base_pipeline.with_loss_config(self._loss_config)
                # while playing forward, frame index-1 was gridded as the previous pair's frame 2
                prev = self.cache.peek(self._key(seq, index - 1)) if index > 1 else None
        if not owner:
            return self._seen(fut.result())
        try:
            frame_1, frame_2 = self.frame(seq, index - 1), self.frame(seq, index)
            grid_1 = prev.flow.grid_2 if prev is not None else self._grid_ready(seq, index - 1)
            grid_2 = self._grid_ready(seq, index)
            with self._compute_gate:
                t0 = time.perf_counter()
                flow = pipeline.run_flow(
                    frame_1,
                    frame_2,
                    grid_1=grid_1,
                    grid_2=grid_2,
                    defer_backward=True,
                    grid_0=self._previous_grid(seq, index, prev, pipeline),
                )
                wall_ms = 1000.0 * (time.perf_counter() - t0)
            # The next scan, after the flow: gridded during the network it took a core from
            # the network's two threads (a step's network 101 -> 141 ms on 2 cores, AVX2);
            # now it overlaps the image, the analysis and the time before the next click.
            self._grid_ahead(seq, index + 1, pipeline)
            # the analysis comes after the flow is shown (or when a client asks for it first)
            # every analysis runs on the analyses' worker, at its lower priority, whoever
            # asks (a client waits for it there): one at a time, the played frames' network first
            entry = PairEntry(flow, key, partial(self._analyse_on_worker, pipeline))
            with self.lock:
                self.cache.put(key, entry)
                self._inflight.pop(key, None)
                self.last_compute_ms = {**flow.timings_ms, "wall": round(wall_ms, 2)}
            fut.set_result(entry)
            self._analyse_later(entry)
            return self._seen(entry)
        except BaseException as exc:
            with self.lock:
                self._inflight.pop(key, None)
            fut.set_exception(exc)
            raise

    def _analyse_on_worker(self, pipeline: FlowPipeline, flow: PairFlow) -> PairResult:
        return self._analyses.call(lambda: pipeline.analyse(flow))

    def _previous_grid(
        self, seq: str, index: int, prev: PairEntry | None, pipeline: FlowPipeline
    ) -> Callable[[], GridMap | None]:
        """What makes the grid of frame index-2, the scan before the pair (index-1, index)
        that the refinement reads for slow walkers (flowcore.refine.refine_walkers): the
        previous pair's first grid where it is cached, else frame index-2 gridded when the
        analysis first asks (never before the first image). None for the pair (0, 1)."""
        if index < 2:
            return lambda: None
        if prev is not None:
            grid = prev.flow.grid_1
            return lambda: grid
        return lambda: pipeline.grids(self.frame(seq, index - 2))

    def _remember_motion(self, seq: str, key: ResultKey, T_2_from_1: np.ndarray) -> None:
        """Keep the pair's motion for the trajectory (survives cache eviction; 128 B a pair).

        One table per (sequence, weights, loss settings but the weights), the newest
        :data:`MOTION_TABLES` of them: a slider move keeps the table (the motion does not
        depend on the loss weights), a finetune starts a new one.
        """
        table_key = (seq, key.weights, key.analysis)
        table = self._motions.pop(table_key, {})
        table[key.index] = T_2_from_1
        self._motions[table_key] = table  # re-inserted: newest last
        while len(self._motions) > MOTION_TABLES:
            self._motions.pop(next(iter(self._motions)))

    def view_png(self, seq: str, index: int, view: str) -> bytes:
        """PNG of one view of frame ``index`` (rendered once per cached result)."""
        entry = self.pair(seq, index)
        return self.rendered(entry, f"png:{view}", lambda: encode_png(self.view_rgb(entry, view)))

    def view_rgb(self, entry: CachedPair, view: str) -> np.ndarray:
        """(H, W, 3) uint8 colouring of one view of a cached result (read-only, memoised)."""
        if view in FLOW_ONLY_VIEWS or view in entry.flow.grid_2.layer_names:
            # the first image: from the flow, without waiting for the analysis
            return self.rendered(entry, f"rgb:{view}", lambda: render_flow_view(entry.flow, view))
        return self.rendered(entry, f"rgb:{view}", lambda: render_view(self.analysed(entry), view))

    def rendered(self, entry: CachedPair, name: str, make):
        """Memoise a rendering on a cache entry, keeping the cache's byte count right."""
        value, new = entry.memo(name, make)
        if new:
            with self.lock:
                if self.cache.peek(entry.key) is entry.entry:
                    self.cache.resize(entry.key)
        return value

    def cache_stats(self) -> CacheStats:
        with self.lock:
            return self.cache.stats()

    # -- trajectory -----------------------------------------------------------------------------
    def reference_poses(self, seq: str) -> tuple[np.ndarray | None, str | None]:
        with self.lock:
            if seq in self._reference:
                return self._reference[seq]
        sequence = self.sequence(seq)
        try:
            poses, note = np.asarray(sequence.poses(), dtype=np.float64), None
        except FlowvizError as exc:  # e.g. KITTI odometry 11-21 ship no poses
            poses, note = None, str(exc)
        with self.lock:
            self._reference[seq] = (poses, note)
        return poses, note

    def trajectory(
        self, seq: str, *, compute_to: int | None = None, max_compute: int | None = None
    ) -> TrajectoryView:
        """Estimated (from the pairs known so far) and reference trajectories.

        ``compute_to`` computes missing pairs up to that frame, at most ``max_compute``
        (default ``config.max_trajectory_compute``) of them per call.
        """
        n = len(self.sequence(seq))
        cap = self.config.max_trajectory_compute if max_compute is None else max_compute
        computed = 0
        if compute_to is not None:
            self.check_frame(seq, compute_to)
            while computed < cap:
                with self.lock:
                    motions = dict(self._motions.get(self._table_key(seq), {}))
                missing = first_missing(motions, compute_to + 1)
                if missing is None:
                    break
                self.analysed(self.pair(seq, missing))
                computed += 1
        with self.lock:
            motions = dict(self._motions.get(self._table_key(seq), {}))
        poses, note = self.reference_poses(seq)
        est = estimated_track(motions)
        ref = None if poses is None else reference_track(poses)
        kiss, kiss_note = None, None
        if poses is None:
            track = self.kiss_track(seq)
            kiss = track.track()
            kiss_note = track.note or (
                None if kiss is not None else "not computed yet: compute the trajectory"
            )
        return TrajectoryView(
            seq, n, est, ref, note, computed, len(est.frames) == n, kiss, kiss_note
        )

    def kiss_track(self, seq: str) -> KissTrack:
        """KISS-ICP's odometry of ``seq`` (a sequence without reference poses)."""
        with self.lock:
            return self._kiss.setdefault(seq, KissTrack())

    def _missing_pairs(self, seq: str, key, target: int) -> list[int]:
        """The pairs in [1, target] whose network motion (under ``key``: sequence, model
        version, weights) is missing or, without reference poses, whose frame KISS-ICP
        has not registered yet."""
        with self.lock:
            known = dict(self._motions.get(key, {}))
        kiss = self.kiss_track(seq) if self.reference_poses(seq)[0] is None else None
        return [
            i
            for i in range(1, target + 1)
            if i not in known or (kiss is not None and not kiss.stopped and kiss.count <= i)
        ]

    def trajectory_job(self, seq: str, compute_to: int) -> WorkJob | None:
        """Queue (or renew) the job that computes the missing pairs up to ``compute_to`` with
        the current model and weights (and, without reference poses, KISS-ICP's poses of
        the same frames); None when none is missing. One job per sequence, model version
        and weights: a second client asking joins (and renews) it. Each step is one pair
        (a "work" change: progress per pair)."""
        self.check_frame(seq, compute_to)
        with self.lock:
            key = self._table_key(seq)

        def left(target: int) -> int:
            return len(self._missing_pairs(seq, key, target))

        existing = self.work.find("trajectory", key)
        if existing is not None:
            target = max(existing.target or 0, compute_to)
            return self.work.renew(
                existing.id, target=target, total=max(existing.done + left(target), 1)
            )
        missing = left(compute_to)
        if missing == 0:
            return None

        def step(job: WorkJob) -> bool:
            with self.lock:
                if self._table_key(seq) != key:
                    job.reason = "the served weights or the loss settings changed; ask again"
                    return True
            missing = self._missing_pairs(seq, key, job.target)
            if not missing:
                return True
            i = missing[0]
            with self.lock:
                has_motion = i in self._motions.get(key, {})
            if not has_motion:
                self.analysed(self.pair(seq, i))
            if self.reference_poses(seq)[0] is None:
                self.kiss_track(seq).extend_to(i, lambda k: self.frame(seq, k).points_lidar)
            job.done += 1
            return not self._missing_pairs(seq, key, job.target)

        return self.work.submit(
            "trajectory",
            seq,
            step,
            key=key,
            target=compute_to,
            total=missing,
            lease_s=LEASE_S,
            prefix="tr",
        )

    # -- finetune jobs (records; app.finetune runs them) ---------------------------------------
    def create_job(self, seq: str, frame: int, settings: FinetuneSettings | None) -> FinetuneJob:
        """Record a queued finetune job (``settings`` None: the current ones); JobConflict
        while one runs."""
        with self.lock:
            job = self.jobs.create(seq, frame, settings or self._settings)
        self._emit("job", job_id=job.id)
        return self.job(job.id)

    def job(self, job_id: str) -> FinetuneJob | None:
        """A copy of the job record (safe to read while the job runs)."""
        with self.lock:
            job = self.jobs.get(job_id)
            return None if job is None else replace(job, curve=list(job.curve))

    def update_job(self, job_id: str, **fields) -> None:
        with self.lock:
            job = self.jobs.get(job_id)
            assert job is not None
            for k, v in fields.items():
                setattr(job, k, v)
        self._emit("job", job_id=job_id)

    # -- life cycle ------------------------------------------------------------------------------
    def end_polls(self) -> None:
        """Mark the state closed: open long-polls answer at once (the first step of a
        shutdown, before the HTTP server waits for its connections)."""
        self._closed.set()

    def close(self) -> None:
        """Mark the state closed (long-polls return) and stop the work queue; the services'
        threads are stopped by :meth:`app.services.Services.close`."""
        self.end_polls()
        self.work.close()
        self._analyses.close()
        self._grid_pool.shutdown(wait=False, cancel_futures=True)

    @property
    def closed(self) -> bool:
        return self._closed.is_set()
