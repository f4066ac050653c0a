"""Build the shared state from a :class:`ServeConfig`: the model, the catalogue, the sequence.

With no ``--checkpoint`` the shipped checkpoint is loaded; a build that ships none falls
back to untrained (seeded) weights with a warning on stderr and in the UI, so the app
still starts and every view still renders.

The camera network (the camera flow ``model``, :mod:`flowcore.camera.network`) is loaded
once here too: ``--camera-checkpoint`` must load (a bad file stops the start-up); without
it the shipped ``camera.pt`` is taken when the build ships one, else the server has no
camera network and the camera views and extraction offer ``dis`` and ``gt`` only.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import replace

from app.catalogue import Catalogue, Opener, default_opener, normalise_seq_id
from app.config import ServeConfig
from app.model_store import ModelOrigin, ModelStore
from app.services import Services
from app.state import AppState
from flowcore.camera.network import (
    CameraNetwork,
    default_camera_checkpoint_path,
    load_camera_checkpoint,
    load_default_camera_network,
)
from flowcore.errors import FlowvizError
from flowcore.model.precision import resolve_precision
from flowcore.pipeline import FlowPipeline

log = logging.getLogger("flowviz.app")


def load_pipeline(config: ServeConfig) -> tuple[FlowPipeline, ModelOrigin]:
    """The pipeline for ``config.checkpoint`` (errors propagate: an explicit file must load)."""
    if config.checkpoint is not None:
        pipeline = FlowPipeline.from_checkpoint(config.checkpoint)
        return pipeline, ModelOrigin(pipeline.checkpoint_path, untrained=False)
    try:
        pipeline = FlowPipeline.from_checkpoint(None)
        return pipeline, ModelOrigin(pipeline.checkpoint_path, untrained=False)
    except FlowvizError as exc:
        note = f"no shipped checkpoint ({exc}); serving UNTRAINED weights: flows are noise until finetuned"
        print(f"flowviz serve: warning: {note}", file=sys.stderr)
        return FlowPipeline.untrained(), ModelOrigin(None, untrained=True, note=note)


def load_camera_network(config: ServeConfig) -> CameraNetwork | None:
    """The camera network for ``config.camera_checkpoint`` (errors propagate: an explicit
    file must load); None: the shipped one, or no camera network when the build ships none."""
    if config.camera_checkpoint is not None:
        return load_camera_checkpoint(config.camera_checkpoint)[0]
    try:
        default_camera_checkpoint_path()
    except FlowvizError:
        print(
            "flowviz serve: no shipped camera checkpoint (camera.pt) and no --camera-checkpoint: "
            "camera flows dis and gt only",
            file=sys.stderr,
        )
        return None
    return load_default_camera_network()  # a shipped file that does not load: an error


def warm_up(pipeline: FlowPipeline) -> None:
    """Run the network once on an empty grid pair, so that a graph runtime builds (or
    reads from its disk cache) and checks its graph at start-up, not on the first frame."""
    import torch

    size = pipeline.spec.size
    x = torch.zeros(1, pipeline.model_config.in_channels, size, size)
    t0 = time.perf_counter()
    pipeline.infer(x, x)
    info = pipeline.runtime_info()
    log.info(
        "network runtime %s %s ready in %.1f s%s",
        info["runtime"],
        info["precision"],
        time.perf_counter() - t0,
        f" (fell back: {info['fallback_reason']})" if info.get("fallback_reason") else "",
    )


FROM_CONFIG = object()  # build_services' camera_network default: load what config names


def build_services(
    config: ServeConfig,
    *,
    pipeline: FlowPipeline | None = None,
    origin: ModelOrigin | None = None,
    opener: Opener = default_opener,
    camera_network: CameraNetwork | None | object = FROM_CONFIG,
) -> Services:
    """The services around the state for ``config``; pass ``pipeline`` (and ``opener``) to serve something else
    (tests), ``camera_network`` (a network or None: none) to skip loading the configured one."""
    if pipeline is None:
        pipeline, origin = load_pipeline(config)
        pipeline = replace(
            pipeline, bf16_autocast=resolve_precision(config.precision), runtime=config.runtime
        )
        warm_up(pipeline)
    if camera_network is FROM_CONFIG:
        camera_network = load_camera_network(config)
    origin = origin or ModelOrigin(
        pipeline.checkpoint_path, untrained=pipeline.checkpoint_path is None
    )
    catalogue = Catalogue.for_serve(config.seq, config.data_root, opener=opener)
    store = ModelStore(
        pipeline.model,
        pipeline.model_config,
        origin,
        save_dir=config.save_dir,
        max_saves=config.max_saves,
        max_save_mb=config.max_save_mb,
    )
    seq = normalise_seq_id(config.seq)  # Catalogue.for_serve always lists it
    state = AppState(
        catalogue=catalogue,
        pipeline=pipeline,
        model_store=store,
        config=config,
        seq=seq,
        camera_network=camera_network,
    )
    return Services.around(state)
