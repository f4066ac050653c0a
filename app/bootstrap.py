"""Build the shared state from a :class:`ServeConfig`: the model, the catalogue, the sequence.

With no ``--checkpoint`` the shipped checkpoint is loaded; a build that ships none falls
back to untrained (seeded) weights with a warning on stderr and in the UI, so the app
still starts and every view still renders.
"""

from __future__ import annotations

import sys
from dataclasses import replace

from app.catalogue import Catalogue, Opener, default_opener, normalise_seq_id
from app.config import ServeConfig
from app.model_store import ModelOrigin, ModelStore
from app.state import AppState
from flowcore.errors import FlowvizError
from flowcore.model.precision import resolve_precision
from flowcore.pipeline import FlowPipeline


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


def build_state(
    config: ServeConfig,
    *,
    pipeline: FlowPipeline | None = None,
    origin: ModelOrigin | None = None,
    opener: Opener = default_opener,
) -> AppState:
    """The state for ``config``; pass ``pipeline`` (and ``opener``) to serve something else (tests)."""
    if pipeline is None:
        pipeline, origin = load_pipeline(config)
        pipeline = replace(pipeline, bf16_autocast=resolve_precision(config.precision))
    origin = origin or ModelOrigin(
        pipeline.checkpoint_path, untrained=pipeline.checkpoint_path is None
    )
    catalogue = Catalogue.for_serve(config.seq, config.data_root, opener=opener)
    store = ModelStore(pipeline.model, pipeline.model_config, origin, save_dir=config.save_dir)
    seq = normalise_seq_id(config.seq)  # Catalogue.for_serve always lists it
    return AppState(
        catalogue=catalogue, pipeline=pipeline, model_store=store, config=config, seq=seq
    )
