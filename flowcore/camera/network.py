"""The trained camera networks: checkpoint files and inference on one image pair.

A camera checkpoint is a grid checkpoint (:mod:`flowcore.train.checkpoint`: format tag,
the frontend's ``ModelConfig`` and weights) with ``kind`` = "camera" and the backend's
``backend_config`` and ``backend_state`` beside it, so the same validation (format, finite
weights, matching shapes) applies to both networks.

Inference (:func:`network_flows`): the frontend sees image - 0.5 (as in training), its
finest flow (1/4 resolution with ``reduced_field``) is bilinearly up-sampled to the image;
both directions, so that the weights of :class:`flowcore.camera.flows.CameraPairFlow` are
UnFlow's forward-backward consistency mask times the border mask, as for DIS.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flowcore.camera.backend import BackendConfig, BackendOutput, MotionBackend
from flowcore.camera.frontend import build_camera_frontend, image_to_tensor
from flowcore.config_io import from_dict, to_dict
from flowcore.errors import FlowvizError
from flowcore.losses.objective import upsample_flow
from flowcore.model import FlowNetC, ModelConfig
from flowcore.train.checkpoint import (
    CheckpointError,
    check_tensor_dict,
    load_checkpoint,
    save_checkpoint,
)

KIND = "camera"
DEFAULT_CAMERA_NAME = "camera.pt"


@dataclass(eq=False)
class CameraNetwork:
    """frontend (FlowNetC, 3 input channels), backend, and where they came from."""

    frontend: FlowNetC
    backend: MotionBackend
    path: Path | None = None
    sha256: str = ""
    step: int | None = None

    def eval(self) -> CameraNetwork:
        self.frontend.eval()
        self.backend.eval()
        return self


def frontend_input(image: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] -> the frontend's input (centred)."""
    return image - 0.5


def save_camera_checkpoint(
    path: str | Path,
    frontend: torch.nn.Module,
    model_config: ModelConfig,
    backend: MotionBackend,
    *,
    half: bool = False,
    **extra,
) -> Path:
    """Write both networks atomically (``half``: float16 weights); ``extra`` as
    :func:`flowcore.train.checkpoint.save_checkpoint` (optimiser states, step, ...)."""
    state = {k: v.detach().cpu() for k, v in backend.state_dict().items()}
    if half:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    return save_checkpoint(
        path,
        frontend,
        model_config,
        half=half,
        kind=KIND,
        backend_config=to_dict(backend.config),
        backend_state=state,
        **extra,
    )


def load_camera_checkpoint(path: str | Path):
    """(CameraNetwork in eval mode, LoadedCheckpoint) of a camera checkpoint.

    Raises:
        CheckpointError: not a readable flowviz checkpoint, not a camera one (a grid
            checkpoint), weights that do not fit or are not finite.
    """
    ckpt = load_checkpoint(path)
    if ckpt.extra.get("kind") != KIND:
        raise CheckpointError(
            f"{path}: not a camera checkpoint (a grid checkpoint? it has no camera backend)"
        )
    try:
        backend_config = from_dict(BackendConfig, ckpt.extra["backend_config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: backend config in checkpoint is invalid: {exc}") from None
    state = ckpt.extra.get("backend_state")
    if not isinstance(state, dict) or not state:
        raise CheckpointError(f"{path}: checkpoint has no backend weights")
    check_tensor_dict(Path(path), "backend_state", state)
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    if any(v.is_floating_point() and not torch.isfinite(v).all() for v in state.values()):
        raise CheckpointError(f"{path}: checkpoint has non-finite backend weights")
    frontend = build_camera_frontend(ckpt.model_config)
    backend = MotionBackend(backend_config)
    try:
        frontend.load_state_dict(ckpt.model_state, strict=True)
        backend.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"{path}: weights do not fit the networks: {first}") from None
    net = CameraNetwork(frontend, backend, Path(path), ckpt.sha256, ckpt.extra.get("step"))
    return net.eval(), ckpt


def default_camera_checkpoint_path() -> Path:
    """The shipped camera checkpoint; raises FlowvizError if this build ships none."""
    from flowcore.train.default import shipped_path

    return shipped_path(DEFAULT_CAMERA_NAME, "camera checkpoint")


@functools.lru_cache(maxsize=1)
def load_default_camera_network() -> CameraNetwork:
    """The shipped camera networks, loaded once per process (inference only)."""
    return load_camera_checkpoint(default_camera_checkpoint_path())[0]


@torch.no_grad()
def network_flows(
    net: CameraNetwork, image_1: np.ndarray, image_2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Frontend flows of a pair of (H, W, 3) uint8 images: (fw, bw), each (2, H, W) float32
    in pixels, fw = flow_2_from_1 at frame-1 pixels, bw = flow_1_from_2."""
    if np.shape(image_1) != np.shape(image_2):
        raise FlowvizError(
            f"the images of a pair differ in size: {np.shape(image_1)}, {np.shape(image_2)}"
        )
    t1, t2 = frontend_input(image_to_tensor(image_1)), frontend_input(image_to_tensor(image_2))
    size = tuple(t1.shape[-2:])
    x1, x2 = torch.cat([t1, t2]), torch.cat([t2, t1])
    flow = upsample_flow(net.frontend(x1, x2)[0], size)
    return flow[0].numpy().astype(np.float32), flow[1].numpy().astype(np.float32)


@torch.no_grad()
def backend_motion(
    net: CameraNetwork,
    image_1: np.ndarray,
    image_2: np.ndarray,
    flow: np.ndarray,
    ref_mask: np.ndarray,
) -> BackendOutput:
    """The backend's motion and motion mask of one pair: images (H, W, 3) uint8, flow (2, H,
    W) px (the frontend's), ref_mask (H, W) in [0, 1] (or its inverse for an object)."""
    t1, t2 = image_to_tensor(image_1), image_to_tensor(image_2)
    ref = torch.from_numpy(np.asarray(ref_mask, dtype=np.float32))[None, None]
    f = torch.from_numpy(np.nan_to_num(np.asarray(flow, dtype=np.float32)))[None]
    return net.backend(t1, t2, ref, f)


def ship_camera_checkpoint(run_dir: str | Path, *, checkpoint: str = "final.pt", dest_dir=None):
    """Copy a camera training run's networks into the package: ``camera.pt`` (float16,
    no optimiser state) and ``camera.json`` beside it (sha256, step, source, the run's
    training config). ``python -m flowcore.camera.network RUN_DIR [CHECKPOINT]``."""
    from flowcore.camera.train_config import load_camera_train_config
    from flowcore.config_io import to_dict
    from flowcore.train.default import CHECKPOINT_DIR, write_ship_record

    dest_dir = Path(dest_dir) if dest_dir is not None else CHECKPOINT_DIR
    run_dir = Path(run_dir)
    src = run_dir / checkpoint
    net, ckpt = load_camera_checkpoint(src)
    config = load_camera_train_config(run_dir / "config.yaml")
    if config.model != ckpt.model_config or config.backend != net.backend.config:
        raise FlowvizError(f"{src}: its networks differ from {run_dir / 'config.yaml'}")
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = save_camera_checkpoint(
        dest_dir / DEFAULT_CAMERA_NAME,
        net.frontend,
        ckpt.model_config,
        net.backend,
        half=True,
        step=ckpt.extra.get("step"),
        name=config.name,
        crop_hw=list(config.data.crop_hw),
    )
    write_ship_record(out, src, ckpt.extra.get("step"), to_dict(config))
    return out


if __name__ == "__main__":  # pragma: no cover - a maintainer's command
    import sys

    args = sys.argv[1:]
    if not 1 <= len(args) <= 2:
        sys.exit("usage: python -m flowcore.camera.network RUN_DIR [CHECKPOINT_NAME]")
    print(ship_camera_checkpoint(args[0], **({"checkpoint": args[1]} if len(args) == 2 else {})))
