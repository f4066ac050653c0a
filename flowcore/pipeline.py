"""One entry point for everything shown about a frame pair (DESIGN.md "The shape").

``FlowPipeline.run(frame_1, frame_2)`` grids both scans, runs the network in both
directions, fits the rigid motion, derives the masks, propagates the boxes and scores the
pair; the app, ``flowviz eval`` and the examples all read the one :class:`PairResult` it
returns and never recompute pieces of it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from flowcore.eval.flow_metrics import flow_errors, moving_iou
from flowcore.eval.propagation import boxes_on_grid, propagate_boxes, tracking_iou
from flowcore.eval.trajectory import se2_to_se3
from flowcore.frame import Boxes, Frame
from flowcore.grid import GridConfig, GridMap, compute_grid, normalise_layers
from flowcore.grid.gt import ego_flow_cells, rasterise_gt
from flowcore.grid.spec import GridSpec
from flowcore.losses import LossConfig, analyse_pair, upsample_flow
from flowcore.model import ModelConfig, build_model
from flowcore.model.runtime import RunnerCache, make_runner
from flowcore.model.staged import Deferred, GridEncodings, StagedPair, can_stage
from flowcore.model.tiling import tiled_pair_flow
from flowcore.refine import (
    DEFAULT_REFINE,
    EGO_SECOND_PASS_SIGMAS_CELLS,
    RefinedFlow,
    check_refine_mode,
    ego_cells,
    ego_flow_before,
    refine_ego,
    refine_objects,
    refine_walkers,
    refined_static_cells,
)
from flowcore.train.blur import blur_layers


@dataclass(frozen=True)
class PairResult:
    """Everything about the pair (frame_1 -> frame_2). Arrays are numpy, grids (H, W).

    Flows are (2, H, W) in cells (channel 0 along columns, 1 along rows), sampled at frame-1
    cells (``flow_fw`` = f_{2<-1}) or frame-2 cells (``flow_bw`` = f_{1<-2}). Masks are (H, W)
    in [0, 1] with 1 = visible / static. ``T_2_from_1`` is the fitted rigid motion (metres).
    """

    index_1: int
    index_2: int
    spec: GridSpec
    grid_1: GridMap
    grid_2: GridMap
    occupancy_1: np.ndarray
    flow_fw: np.ndarray
    flow_bw: np.ndarray
    motion_flow: np.ndarray
    compensated_flow: np.ndarray
    occlusion_mask: np.ndarray
    motion_mask: np.ndarray
    spatial_mask: np.ndarray
    T_2_from_1: np.ndarray
    boxes_last: Boxes
    boxes_current: Boxes
    boxes_propagated: Boxes
    losses: dict[str, float]
    metrics: dict[str, float | None]
    timings_ms: dict[str, float]
    gt_flow: np.ndarray | None = None
    gt_moving_mask: np.ndarray | None = None
    gt_valid: np.ndarray | None = None
    # the network's flow refined after the rigid fit (flowcore.refine; None where the
    # pipeline does not refine or the flow is not the network's) and the movers it holds
    refined_flow: np.ndarray | None = None
    refined_moving_mask: np.ndarray | None = None

    @property
    def output_flow(self) -> np.ndarray:
        """(2, H, W) the pipeline's answer for the pair: :attr:`refined_flow` where the
        flow was refined, else :attr:`flow_fw`. Boxes, flow errors and extraction use it."""
        return self.refined_flow if self.refined_flow is not None else self.flow_fw

    def views(self) -> dict[str, np.ndarray]:
        """Name -> array of every 2D view the app shows (flows (2,H,W), masks and layers (H,W))."""
        out: dict[str, np.ndarray] = {
            "scene_flow": self.flow_fw,
            "motion_flow": self.motion_flow,
            "compensated_flow": self.compensated_flow,
            "occlusion_mask": self.occlusion_mask,
            "motion_mask": self.motion_mask,
            "spatial_mask": self.spatial_mask,
        }
        for name, layer in zip(self.grid_2.layer_names, self.grid_2.layers, strict=False):
            out[name] = layer
        out["refined_flow"] = self.output_flow
        if self.gt_flow is not None:
            out["gt_flow"] = self.gt_flow
        return out


@dataclass(frozen=True)
class PairInputs:
    """What a flow method may look at: both frames, their grids and the network inputs
    (1, C, H, W)."""

    frame_1: Frame
    frame_2: Frame
    grid_1: GridMap
    grid_2: GridMap
    x1: torch.Tensor
    x2: torch.Tensor
    spec: GridSpec


@dataclass(frozen=True)
class PairFlow:
    """The pair's grids and both flows before the analysis (:meth:`FlowPipeline.run_flow`).

    x1, x2: network inputs (1, C, H, W); occ1, occ2: occupancy (1, 1, H, W); fw, bw: flows
    (1, 2, H, W) in cells (f_{2<-1} at frame-1 cells, f_{1<-2} at frame-2 cells), torch.
    ``backward`` holds bw, computed when first read where the pipeline deferred it
    (``run_flow(defer_backward=True)``: the app's first image needs only fw).
    """

    frame_1: Frame
    frame_2: Frame
    grid_1: GridMap
    grid_2: GridMap
    x1: torch.Tensor
    x2: torch.Tensor
    occ1: torch.Tensor
    occ2: torch.Tensor
    fw: torch.Tensor
    backward: Deferred
    timings_ms: dict[str, float]
    # the flows are the network's (the pipeline's own, or a FlowFn marked network_flow):
    # the pipeline's refinement applies to them, never to a baseline's
    refinable: bool = True
    # the grid of the scan before frame_1 (a GridMap, or None where the sequence has none),
    # made when the refinement first reads it (flowcore.refine.refine_walkers)
    previous: Deferred = field(default_factory=lambda: Deferred.ready(None))

    @property
    def grid_0(self) -> GridMap | None:
        """The previous scan's grid (frame index_1 - 1), made now if it was deferred."""
        return self.previous.get()

    @property
    def bw(self) -> torch.Tensor:
        """(1, 2, H, W) f_{1<-2} at frame-2 cells (computed now if it was deferred)."""
        return self.backward.get()

    @property
    def flow_fw(self) -> np.ndarray:
        """(2, H, W) f_{2<-1} in cells, numpy (what ``PairResult.flow_fw`` will hold)."""
        return self.fw[0].cpu().numpy()

    @property
    def occupancy_1(self) -> np.ndarray:
        return self.occ1[0, 0].cpu().numpy() > 0


# A flow method: inputs -> (flow_2_from_1, flow_1_from_2), each (1, 2, H, W) in cells.
FlowFn = Callable[[PairInputs], tuple[torch.Tensor, torch.Tensor]]


@dataclass
class FlowPipeline:
    """The model with the settings needed to turn two frames into a :class:`PairResult`.

    ``loss_config`` holds the loss weights (the app's sliders); it changes the reported
    per-term losses, never the flow.
    """

    model: torch.nn.Module
    model_config: ModelConfig
    loss_config: LossConfig = field(default_factory=LossConfig)
    spec: GridSpec = field(default_factory=GridSpec)
    grid_config: GridConfig = field(default_factory=GridConfig)
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    checkpoint_path: Path | None = None
    # Run the network on overlapping tiles of this many cells (the training window of the
    # checkpoint, see flowcore.model.tiling); None = the whole grid in one pass.
    tile_cells: int | None = None
    tile_overlap_cells: int = 16
    # Run the network under bfloat16 autocast (flowcore.model.precision; the app turns it
    # on where the CPU has bf16 units). Flows come back float32 either way.
    bf16_autocast: bool = False
    # Where the network runs (flowcore.model.runtime): "pytorch", "openvino", "onnxruntime"
    # or "auto" (the measured default); a graph runtime that is absent or fails its check
    # falls back to PyTorch eager, and runtime_info() says which ran.
    runtime: str = "pytorch"
    runners: RunnerCache = field(default_factory=RunnerCache, repr=False, compare=False)
    # Test-time refinement after the network's rigid fit (flowcore.refine, REFINE_MODES):
    # "ego_objects" (what from_checkpoint gives, DEFAULT_REFINE), "objects" or "none"
    refine: str = "none"
    # Gaussian blur (sigma in cells, 0 = none) of the network's inputs, as the network saw
    # its inputs in training (the run's final blur.sigma_end_cells; the checkpoint records
    # it as input_blur_sigma_cells). Only the network sees it: the grids, the losses and the
    # refinement keep the sharp layers.
    input_blur_sigma_cells: float = 0.0
    # encoder features of the last grids (flowcore.model.staged), shared by the copies:
    # stepping forward, frame i's grid is encoded once for the pairs (i-1, i) and (i, i+1)
    encodings: GridEncodings = field(default_factory=GridEncodings, repr=False, compare=False)

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, **kwargs) -> FlowPipeline:
        """Load ``path``, or the shipped default checkpoint when None (no download). A
        ``path`` that is no file but a shipped network's name ("default", "width05":
        :data:`flowcore.train.default.SHIPPED_NETWORKS`) loads that network.

        A checkpoint trained on windows (``crop_cells`` recorded in it) runs on tiles of
        :func:`default_tile_cells` unless ``tile_cells`` is passed (None = whole grid).
        """
        from flowcore.train.checkpoint import load_model
        from flowcore.train.default import (
            SHIPPED_NETWORKS,
            default_checkpoint_path,
            named_checkpoint_path,
        )

        if path is None:
            path = default_checkpoint_path()
        elif not Path(path).exists() and str(path) in SHIPPED_NETWORKS:
            path = Path(named_checkpoint_path(str(path)))
        else:
            path = Path(path)
        model, ckpt = load_model(path)
        extra = ckpt.extra
        if "loss_config" in extra and "loss_config" not in kwargs:
            from flowcore.config_io import from_dict
            from flowcore.train.checkpoint import CheckpointError

            try:
                kwargs["loss_config"] = from_dict(LossConfig, extra["loss_config"])
            except (TypeError, ValueError) as exc:
                raise CheckpointError(
                    f"{path}: loss config in checkpoint is invalid: {exc}"
                ) from None
        if "tile_cells" not in kwargs:
            # the tile chosen when the checkpoint was shipped, else the rule of thumb
            shipped_tile = extra.get("tile_cells")
            kwargs["tile_cells"] = (
                int(shipped_tile)
                if isinstance(shipped_tile, int) and shipped_tile > 0
                else default_tile_cells(extra.get("crop_cells"), model.total_stride)
            )
        kwargs.setdefault("refine", DEFAULT_REFINE)
        # the blur the network's inputs had in training (checked by load_checkpoint)
        kwargs.setdefault("input_blur_sigma_cells", float(extra.get("input_blur_sigma_cells", 0.0)))
        return cls(model=model, model_config=ckpt.model_config, checkpoint_path=path, **kwargs)

    @classmethod
    def untrained(
        cls, model_config: ModelConfig | None = None, *, seed: int = 0, **kwargs
    ) -> FlowPipeline:
        cfg = model_config or ModelConfig()
        torch.manual_seed(seed)
        return cls(model=build_model(cfg).eval(), model_config=cfg, **kwargs)

    def with_loss_config(self, loss_config: LossConfig) -> FlowPipeline:
        return replace(self, loss_config=loss_config)

    # -- stages ------------------------------------------------------------------------
    def grids(self, frame: Frame) -> GridMap:
        return compute_grid(frame.points_lidar, self.spec, config=self.grid_config)

    def tensors(self, grid: GridMap) -> tuple[torch.Tensor, torch.Tensor]:
        """GridMap -> network input (1, C, H, W) and occupancy (1, 1, H, W), on the device."""
        x = torch.from_numpy(normalise_layers(grid)).unsqueeze(0).to(self.device)
        occ = torch.from_numpy((grid.layers[0] > 0).astype(np.float32))[None, None].to(self.device)
        return x, occ

    def runner(self):
        """The network runner for this model, runtime and precision (built once, shared by
        the pipeline's copies)."""
        precision = "bf16" if self.bf16_autocast else "fp32"
        return self.runners.get(
            self.model,
            lambda: make_runner(
                self.model, self.model_config, runtime=self.runtime, precision=precision
            ),
            self.runtime,
            precision,
        )

    def runtime_info(self) -> dict:
        """Which runtime ran the network and at which precision (``runtime``,
        ``precision``, ``requested_runtime``, ``fallback_reason`` where it fell back)."""
        return dict(self.runner().describe())

    def network_input(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) layers as the network reads them: blurred by
        ``input_blur_sigma_cells`` (zero padding: no returns outside the grid)."""
        if self.input_blur_sigma_cells <= 0:
            return x
        return blur_layers(x, self.input_blur_sigma_cells)

    @torch.inference_mode()
    def infer(self, x1: torch.Tensor, x2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Full-resolution forward and backward flow (B, 2, H, W) in cells of the layers
        x1, x2 (blurred here by :meth:`network_input`)."""
        runner = self.runner()
        x1, x2 = self.network_input(x1), self.network_input(x2)

        def pair_fn(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            fw, bw = runner(a, b)  # finest level, both directions
            size = a.shape[-2:]
            return upsample_flow(fw.to(a.device), size), upsample_flow(bw.to(a.device), size)

        if self.tile_cells is None:
            return pair_fn(x1, x2)
        return tiled_pair_flow(
            pair_fn, x1, x2, tile=self.tile_cells, overlap=self.tile_overlap_cells
        )

    def staged(self) -> bool:
        """Whether the network runs in stages (:mod:`flowcore.model.staged`): PyTorch eager
        serving a network that can be split (graph runtimes take whole pairs)."""
        return can_stage(self.model) and self.runner().describe()["runtime"] == "pytorch-eager"

    def network_flows(
        self,
        x1: torch.Tensor,
        x2: torch.Tensor,
        grid_1: GridMap | None = None,
        grid_2: GridMap | None = None,
        *,
        defer_backward: bool = False,
    ) -> tuple[torch.Tensor, Deferred]:
        """The network's forward flow (1, 2, H, W) and its backward flow (a
        :class:`Deferred`, computed now unless ``defer_backward``), in stages where
        :meth:`staged` (``grid_1`` / ``grid_2``: the grids x1, x2 were made from, the keys
        of the kept encodings), else :meth:`infer`."""
        if not self.staged():
            fw, bw = self.infer(x1, x2)
            return fw, Deferred.ready(bw)
        staged = StagedPair(
            self.model,
            self.network_input(x1),
            self.network_input(x2),
            tile=self.tile_cells,
            overlap=self.tile_overlap_cells,
            bf16=self.bf16_autocast,
            encodings=self.encodings,
            grid_1=grid_1,
            grid_2=grid_2,
        )
        fw = staged.forward()
        if defer_backward:
            return fw, Deferred(staged.backward)
        return fw, Deferred.ready(staged.backward())

    def run(
        self,
        frame_1: Frame,
        frame_2: Frame,
        *,
        grid_1: GridMap | None = None,
        grid_2: GridMap | None = None,
        flow_fn: FlowFn | None = None,
        grid_0: GridMap | Callable[[], GridMap | None] | None = None,
    ) -> PairResult:
        """The pair's result. ``grid_1`` / ``grid_2`` reuse grid maps already computed for
        the frames (the previous pair's ``grid_2`` is this pair's ``grid_1``); ``flow_fn``
        replaces the network (baselines, ground truth) and gets the same analysis, so every
        method is scored the same way. ``grid_0``: the grid of the scan before ``frame_1``
        (or what makes it, called only by the refinement), for the walkers of
        :func:`flowcore.refine.refine_walkers`; None where the sequence has no such scan."""
        return self.analyse(
            self.run_flow(
                frame_1, frame_2, grid_1=grid_1, grid_2=grid_2, flow_fn=flow_fn, grid_0=grid_0
            )
        )

    def previous_grid(self, frame_0: Frame | None) -> Callable[[], GridMap | None]:
        """What makes the ``grid_0`` of :meth:`run` from the previous scan (None: none)."""
        return lambda: None if frame_0 is None else self.grids(frame_0)

    def run_flow(
        self,
        frame_1: Frame,
        frame_2: Frame,
        *,
        grid_1: GridMap | None = None,
        grid_2: GridMap | None = None,
        flow_fn: FlowFn | None = None,
        defer_backward: bool = False,
        grid_0: GridMap | Callable[[], GridMap | None] | None = None,
    ) -> PairFlow:
        """The first half of :meth:`run`: grids and both flows, no analysis (what the first
        image of a frame needs; :meth:`analyse` adds the rest). ``defer_backward``: where the
        network runs in stages (:meth:`staged`), the backward flow waits until it is read
        (by the analysis), so this returns after the forward flow."""
        t: dict[str, float] = {}
        t0 = time.perf_counter()
        g1 = grid_1 if grid_1 is not None else self.grids(frame_1)
        g2 = grid_2 if grid_2 is not None else self.grids(frame_2)
        t["grid"] = _ms(t0)
        x1, occ1 = self.tensors(g1)
        x2, occ2 = self.tensors(g2)
        t0 = time.perf_counter()
        if flow_fn is None:
            fw, backward = self.network_flows(x1, x2, g1, g2, defer_backward=defer_backward)
        else:
            fw, bw = flow_fn(PairInputs(frame_1, frame_2, g1, g2, x1, x2, self.spec))
            fw, backward = fw.to(x1), Deferred.ready(bw.to(x1))
        t["inference"] = _ms(t0)
        refinable = flow_fn is None or bool(getattr(flow_fn, "network_flow", False))
        previous = Deferred(grid_0) if callable(grid_0) else Deferred.ready(grid_0)
        return PairFlow(
            frame_1, frame_2, g1, g2, x1, x2, occ1, occ2, fw, backward, t, refinable, previous
        )

    def analyse(self, flow: PairFlow) -> PairResult:
        """The second half of :meth:`run`: losses, rigid fit, masks, boxes, metrics."""
        f = flow
        deferred = not f.backward.done
        bw = f.bw  # the network's backward direction, computed now if it was deferred
        t_bw = {"inference_backward": f.backward.elapsed_ms} if deferred else {}
        t0 = time.perf_counter()
        refine = check_refine_mode(self.refine) if f.refinable else "none"
        result = self._analyse(
            f.frame_1, f.frame_2, f.grid_1, f.grid_2, f.x1, f.x2, f.occ1, f.occ2, f.fw, bw,
            refine=refine, grid_0=f.grid_0 if refine != "none" else None,
        )  # fmt: skip
        t_refine = result.timings_ms  # {"refine": ms} where the flow was refined
        t_analysis = round(_ms(t0) - sum(t_refine.values()), 2)
        t = {**f.timings_ms, **t_bw, **t_refine, "analysis": t_analysis}
        return replace(result, timings_ms={**t, "total": round(sum(t.values()), 2)})

    @torch.inference_mode()
    def _analyse(
        self,
        frame_1,
        frame_2,
        g1,
        g2,
        x1,
        x2,
        occ1,
        occ2,
        fw,
        bw,
        *,
        refine: str = "none",
        grid_0: GridMap | None = None,
    ) -> PairResult:
        a = analyse_pair(
            x1,
            x2,
            fw,
            bw,
            occupancy_1=occ1,
            occupancy_2=occ2,
            config=self.loss_config,
            spec=self.spec,
        )
        flow_fw = fw[0].cpu().numpy()
        motion = a.motion_flow_fw[0].cpu().numpy()
        R = a.R_fw[0].cpu().numpy().astype(np.float64)
        tvec = a.t_fw[0].cpu().numpy().astype(np.float64)
        T_2_from_1 = se2_to_se3(R, tvec)
        occ = occ1[0, 0].cpu().numpy() > 0
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        flow_bw = bw[0].cpu().numpy()
        refined = refined_moving = None
        timings: dict[str, float] = {}
        if refine != "none":
            from flowcore.eval.baselines import layer_image_u8

            t0 = time.perf_counter()
            if refine == "ego_objects":  # the ego motion registered on the static tall cells
                h1, h2 = g1.layer("max_height"), g2.layer("max_height")
                cells = ego_cells(h1, occ, flow_fw, motion)
                T_2_from_1 = refine_ego(h1, h2, cells, T_2_from_1, self.spec)
                motion = ego_flow_cells(T_2_from_1, self.spec)
                yaw = float(np.arctan2(T_2_from_1[1, 0], T_2_from_1[0, 0]))
            image_1, image_2 = layer_image_u8(g1), layer_image_u8(g2)
            ref = refine_objects(image_1, image_2, flow_fw, flow_bw, motion, occupancy_1=occ)
            refined, refined_moving = ref.flow, ref.moving
            if refine == "ego_objects":  # once more on the cells the refinement left static
                static = refined_static_cells(h1, occ, ref, motion)
                T_2 = refine_ego(
                    h1, h2, static, T_2_from_1, self.spec, sigmas_cells=EGO_SECOND_PASS_SIGMAS_CELLS
                )
                motion_2 = ego_flow_cells(T_2, self.spec)
                refined = (refined + (motion_2 - motion)).astype(np.float32)
                T_2_from_1, motion = T_2, motion_2
                yaw = float(np.arctan2(T_2_from_1[1, 0], T_2_from_1[0, 0]))
            if grid_0 is not None:  # the scan before: slow walkers (flowcore.refine)
                ego_bw = ego_flow_before(
                    g1.layer("max_height"), grid_0.layer("max_height"), occ,
                    RefinedFlow(refined, refined_moving, 0), motion, T_2_from_1, self.spec,
                )  # fmt: skip
                walk = refine_walkers(
                    layer_image_u8(grid_0), image_1, image_2,
                    refined, refined_moving, motion, ego_bw,
                )  # fmt: skip
                refined, refined_moving = walk.flow, walk.moving
            timings["refine"] = _ms(t0)
        out_flow = refined if refined is not None else flow_fw
        # only boxes whose centre lies on the grid can be moved by its flow (labels reach 80 m)
        boxes_prop = propagate_boxes(
            frame_1.boxes.select(boxes_on_grid(frame_1.boxes, self.spec)),
            out_flow,
            occ,
            self.spec,
            yaw_delta_rad=yaw,
            max_height_1_m=g1.layer("max_height"),
        )
        metrics: dict[str, float | None] = {}
        iou, _ = tracking_iou(boxes_prop, frame_2.boxes)
        metrics["iou_pct"] = None if iou is None else 100.0 * iou
        gt_flow = gt_moving = gt_valid = None
        if frame_1.gt is not None:
            gt = rasterise_gt(frame_1, frame_2, self.spec)
            gt_flow, gt_moving, gt_valid = gt.flow, gt.moving_mask, gt.valid
            metrics.update(
                flow_errors(
                    out_flow, gt_flow, gt_valid, gt_moving, cell_m=self.spec.cell_m
                ).as_dict()
            )
            # the pipeline's segmentation: the registered movers where it refined
            static = (
                a.masks["motion_fw"][0, 0].cpu().numpy()
                if refined_moving is None
                else (~refined_moving).astype(np.float32)
            )
            m_iou = moving_iou(static, gt_moving, gt_valid)
            metrics["moving_iou_pct"] = None if m_iou is None else 100.0 * m_iou
        return PairResult(
            index_1=frame_1.index,
            index_2=frame_2.index,
            spec=self.spec,
            grid_1=g1,
            grid_2=g2,
            occupancy_1=occ,
            flow_fw=flow_fw,
            flow_bw=flow_bw,
            motion_flow=motion,
            compensated_flow=out_flow - motion,
            occlusion_mask=a.masks["occlusion_fw"][0, 0].cpu().numpy(),
            motion_mask=a.masks["motion_fw"][0, 0].cpu().numpy(),
            spatial_mask=a.masks["spatial_fw"][0, 0].cpu().numpy(),
            T_2_from_1=T_2_from_1,
            boxes_last=frame_1.boxes,
            boxes_current=frame_2.boxes,
            boxes_propagated=boxes_prop,
            losses={k: float(v) for k, v in a.terms.items()} | {"total": float(a.total)},
            metrics=metrics,
            timings_ms=timings,
            gt_flow=gt_flow,
            gt_moving_mask=gt_moving,
            gt_valid=gt_valid,
            refined_flow=refined,
            refined_moving_mask=refined_moving,
        )


def default_tile_cells(crop_cells: int | None, total_stride: int) -> int | None:
    """Tile size for a network trained on ``crop_cells`` windows: the window plus 16 cells,
    rounded up to the network's total stride (it pads every input to that multiple, so a
    160-cell tile costs what a 145-cell one would; measured on the shipped checkpoint,
    160-cell tiles were no less accurate than 144-cell ones and not slower, docs/model.md).
    None (a network trained on whole grids) stays None."""
    if crop_cells is None:
        return None
    return -(-(int(crop_cells) + 16) // total_stride) * total_stride


def _ms(t0: float) -> float:
    return round(1000.0 * (time.perf_counter() - t0), 2)
