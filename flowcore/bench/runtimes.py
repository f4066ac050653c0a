"""``flowviz bench model``'s runtime table: the shipped network on the app's workload, each
CPU runtime side by side in one process, against PyTorch eager fp32.

Workloads (both directions of one 400 x 400 pair, as ``FlowPipeline.infer`` runs them):
``tiles``: the 3 x 3 tiles of 160 cells of the shipped checkpoint (9 tile pairs);
``one_pass``: the whole grid in one pass (1 pair, padded to 416 inside). Inputs are twin
grids (sequence 08, the validation sequence) where the twin is there, else sparse random
grids; the result says which.

Variants (each where it can run here; a skipped one says why):

- ``eager_fp32_reference``: the previous shipped path, ``model(cat(a, b), cat(b, a))``
  (the encoder runs on each grid twice), PyTorch eager fp32, on the previous shipped
  network (:func:`reference_network`). Serving the shipped width-0.25 network: the
  width-0.5 ``width05`` shipped until 2026-12-24, in FlowNetC's +-20 correlation window
  (the issue-19 baseline's network and cost); flow differences are then taken to the
  served network's ``pytorch_fp32`` flow. Otherwise the served weights at +-20 (zeros on
  the displacements the narrowing dropped: the same flow at the old cost), the reference
  of the ratios and of the flow differences alike;
- ``pytorch_fp32``: ``forward_pair`` (each grid through the encoder once), eager fp32;
- ``pytorch_bf16``: the same under bf16 autocast (only where the CPU has bf16 units);
- ``pytorch_fp32_forward_first``: the app's first image after a jump
  (:mod:`flowcore.model.staged`): both grids encoded, the forward direction only;
- ``pytorch_fp32_forward_step``: after a step forward, the first grid's features kept from
  the previous pair: the second grid encoded, the forward direction only. For these two
  the flow difference is the forward flow's (the backward one is not computed);
- ``torch_compile_fp32``: ``torch.compile`` (inductor) of ``forward_pair``, with its
  compile time;
- ``onnxruntime_fp32``, ``openvino_fp32``, ``openvino_bf16`` (bf16 units only): the
  exported graph (flowcore.model.runtime), with its build time;
- ``openvino_int8``: post-training quantisation by NNCF of the OpenVINO graph, calibrated
  on twin 08 grids (where nncf is installed).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from flowcore.model.precision import cpu_has_fast_bf16
from flowcore.model.runtime import (
    GraphRunner,
    RuntimeUnavailable,
    TorchRunner,
    flow_difference,
    runtime_available,
    runtime_version,
)
from flowcore.model.tiling import split_tiles

CALIBRATION_SEQUENCE = "08"
# the tiles of the network shipped until 2026-12-23 (3 x 3 of 160 on the 400-cell grid)
PREVIOUS_TILE_CELLS = 160
# the correlation window of the network shipped until 2026-12-24 (FlowNetC's, in conv3 cells)
PREVIOUS_MAX_DISPLACEMENT = 20


def previous_network(model: torch.nn.Module, config) -> torch.nn.Module:
    """``model`` in the architecture shipped until 2026-12-24: widened to FlowNetC's
    +-20 correlation window with zero weights on the added displacements
    (:func:`flowcore.model.surgery.widen_correlation`), so it gives ``model``'s flow at
    the previous network's cost. ``model`` itself where its window is that wide already."""
    import dataclasses

    from flowcore.model import build_model
    from flowcore.model.surgery import widen_correlation

    wide_md = previous_max_displacement(config)
    if wide_md == config.max_displacement or not hasattr(model, "encode"):
        return model
    wide_config = dataclasses.replace(config, max_displacement=wide_md)
    wide = build_model(wide_config)
    state = {k: v.float() for k, v in model.state_dict().items()}
    wide.load_state_dict(widen_correlation(state, config, wide_config))
    return wide.eval()


@dataclass(frozen=True)
class Reference:
    """The network the ratios are taken against. ``same_weights``: it carries the served
    network's weights (then it gives the served flow, and flow differences are taken to
    it); otherwise they are taken to the served network's own eager fp32 flow."""

    network: torch.nn.Module
    config: object
    name: str
    same_weights: bool


def reference_network(model: torch.nn.Module, config, *, serves_default: bool) -> Reference:
    """What the benches time the served network against: the previous shipped call's
    network. Serving the shipped checkpoint where the package also ships ``width05`` (the
    width-0.5 network shipped until 2026-12-24) of another width: ``width05`` in the +-20
    architecture, the network and cost users had (the issue-19 baseline). Otherwise:
    :func:`previous_network` (the served weights at +-20)."""
    import dataclasses

    from flowcore.errors import FlowvizError
    from flowcore.train.checkpoint import load_model
    from flowcore.train.default import named_checkpoint_path

    net, cfg, name = model, config, "the served weights"
    if serves_default and hasattr(model, "encode"):
        try:
            previous, ckpt = load_model(named_checkpoint_path("width05"))
            if ckpt.model_config.width_mult != config.width_mult:
                net, cfg = previous, ckpt.model_config
                name = f"width05.pt (width {cfg.width_mult}, shipped until 2026-12-24)"
        except FlowvizError:
            pass  # a build without width05: the served weights
    wide_md = previous_max_displacement(cfg)
    return Reference(
        previous_network(net, cfg),
        dataclasses.replace(cfg, max_displacement=wide_md),
        f"{name} at +-{wide_md}",
        same_weights=net is model,
    )


def previous_max_displacement(config) -> int:
    """The window :func:`previous_network` times ``config``'s network at: FlowNetC's +-20
    where the network's is narrower and 20 is a multiple of its stride, else its own."""
    if config.max_displacement < PREVIOUS_MAX_DISPLACEMENT and not (
        PREVIOUS_MAX_DISPLACEMENT % config.corr_stride
    ):
        return PREVIOUS_MAX_DISPLACEMENT
    return config.max_displacement


class _Skip(Exception):
    """A variant not run on this workload (the reason is its message)."""


def _log(msg: str) -> None:
    print(f"bench model: {msg}", file=sys.stderr)


def _network() -> tuple[torch.nn.Module, object, dict]:
    from flowcore.errors import FlowvizError
    from flowcore.pipeline import FlowPipeline

    try:
        p = FlowPipeline.from_checkpoint()
        return p.model, p, {"checkpoint": str(p.checkpoint_path), "untrained": False}
    except FlowvizError as exc:
        from flowcore.model import ModelConfig

        p = FlowPipeline.untrained(ModelConfig(width_mult=0.5, reduced_field=True), tile_cells=160)
        return p.model, p, {"checkpoint": None, "untrained": True, "note": str(exc)}


def _twin_pairs(pipeline, n: int, start: int = 0) -> tuple[list, str]:
    """n consecutive twin 08 pairs as network inputs ((1, C, H, W) each), or random grids."""
    try:
        from flowcore.sources import open_sequence

        seq = open_sequence(CALIBRATION_SEQUENCE, None)
        grids = [pipeline.tensors(pipeline.grids(seq.frame(start + i)))[0] for i in range(n + 1)]
        return [(grids[i], grids[i + 1]) for i in range(n)], f"twin {CALIBRATION_SEQUENCE}"
    except Exception as exc:  # no twin here: random grids (said in the result)
        from flowcore.model.runtime import check_input

        size = pipeline.spec.size
        shape = (1, pipeline.model_config.in_channels, size, size)
        return [check_input(shape, seed=i) for i in range(n)], f"random grids ({exc})"


def _interleaved(variants: dict[str, Callable[[], object]], repeats: int) -> dict[str, dict]:
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for k, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(1e3 * (time.perf_counter() - t0))
    return {
        k: {"median_ms": round(float(np.median(v)), 2), "min_ms": round(min(v), 2)}
        for k, v in times.items()
    }


def _int8_runner(model, config, shape, calib: list[tuple[torch.Tensor, torch.Tensor]]):
    """An OpenVINO int8 graph for ``shape`` by NNCF post-training quantisation."""
    import nncf
    import openvino as ov

    from flowcore.model.runtime import _export_example, exportable_copy

    core = ov.Core()
    with torch.no_grad():
        om = ov.convert_model(exportable_copy(model, config), example_input=_export_example(shape))
    data = nncf.Dataset([(a.numpy(), b.numpy()) for a, b in calib])
    # NNCF draws progress bars on stdout, where --json promises one JSON object
    with contextlib.redirect_stdout(sys.stderr):
        q = nncf.quantize(om, data, subset_size=len(calib), preset=nncf.QuantizationPreset.MIXED)
    compiled = core.compile_model(
        q,
        "CPU",
        {
            "INFERENCE_PRECISION_HINT": "f32",
            "INFERENCE_NUM_THREADS": torch.get_num_threads(),
            "PERFORMANCE_HINT": "LATENCY",
        },
    )
    req = compiled.create_infer_request()

    def run(a: torch.Tensor, b: torch.Tensor):
        out = req.infer([a.numpy(), b.numpy()])
        return torch.from_numpy(np.array(out[0])), torch.from_numpy(np.array(out[1]))

    return run


def time_runtimes(*, repeats: int = 5, calibration_pairs: int = 8, compile: bool = True) -> dict:
    """The runtime table (module docstring) as a JSON-ready dict."""
    model, pipeline, origin = _network()
    config = pipeline.model_config
    tile = pipeline.tile_cells or 160
    pairs, source = _twin_pairs(pipeline, 1 + calibration_pairs)
    x1, x2 = pairs[0]
    ov = pipeline.tile_overlap_cells
    workloads = {
        "tiles": (split_tiles(x1, tile, ov), split_tiles(x2, tile, ov)),
        "one_pass": (x1, x2),
    }
    reference = reference_network(model, config, serves_default=not origin["untrained"])
    out: dict = {
        **origin,
        "model": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "inputs": source,
        "tile_cells": tile,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "cpu_fast_bf16": cpu_has_fast_bf16(),
        "reference": "eager_fp32_reference",
        "reference_network": reference.name,
        "reference_width_mult": reference.config.width_mult,
        "reference_max_displacement": reference.config.max_displacement,
        "workloads": {},
    }
    if tile != PREVIOUS_TILE_CELLS and hasattr(model, "encode"):
        _log(f"the checkpoint's {tile}-cell tiles against the previous {PREVIOUS_TILE_CELLS}")
        out["tile_choice"] = _tile_choice(model, x1, x2, tile, ov, repeats)
    for wname, (a, b) in workloads.items():
        _log(f"runtimes on {wname} {tuple(a.shape)}")
        out["workloads"][wname] = _time_workload(
            model,
            config,
            a,
            b,
            repeats,
            pairs[1:],
            tile if wname == "tiles" else None,
            pipeline,
            compile=compile,
            reference=reference,
        )
    return out


def _staged_calls(model, a: torch.Tensor, b: torch.Tensor):
    """(jump, step): the app's forward-first network calls on the tiles ``a``, ``b``
    (:mod:`flowcore.model.staged`), each returning the finest forward flow. After a jump
    both grids are encoded; after a step forward the first grid's features are the ones a
    previous pair left (encoded once here)."""
    with torch.inference_mode():
        kept_a = model.encode(a)

    def jump():
        with torch.inference_mode():
            return model.flows_from_features(model.encode(a), model.encode(b), a)[0]

    def step():
        with torch.inference_mode():
            return model.flows_from_features(kept_a, model.encode(b), a)[0]

    return jump, step


def _tile_choice(model, x1, x2, tile: int, overlap: int, repeats: int) -> dict:
    """The checkpoint's tiles against :data:`PREVIOUS_TILE_CELLS` ones, PyTorch eager fp32,
    interleaved: the previous shipped call on the previous tiles (the reference), and the
    app's forward-first calls on each (after a jump: both grids encoded; after a step:
    the first grid's features kept). The flows differ by the tiling itself; its accuracy
    is ``flowviz eval --tile-cells``'s to say, not a runtime's."""
    old = (
        split_tiles(x1, PREVIOUS_TILE_CELLS, overlap),
        split_tiles(x2, PREVIOUS_TILE_CELLS, overlap),
    )
    new = (split_tiles(x1, tile, overlap), split_tiles(x2, tile, overlap))

    def reference():
        a, b = old
        with torch.inference_mode():
            return model(torch.cat([a, b]), torch.cat([b, a]))

    old_jump, old_step = _staged_calls(model, *old)
    new_jump, new_step = _staged_calls(model, *new)
    fns = {
        "previous_tiles_eager_fp32_reference": reference,
        "previous_tiles_forward_first_jump": old_jump,
        "previous_tiles_forward_first_step": old_step,
        "tiles_forward_first_jump": new_jump,
        "tiles_forward_first_step": new_step,
    }
    times = _interleaved(fns, repeats)
    ref = times["previous_tiles_eager_fp32_reference"]["median_ms"]
    return {
        "tile_cells": tile,
        "previous_tile_cells": PREVIOUS_TILE_CELLS,
        "tiles": {"checkpoint": len(new[0]), "previous": len(old[0])},
        "cells": {
            "checkpoint": int(new[0][0, 0].numel() * len(new[0])),
            "previous": int(old[0][0, 0].numel() * len(old[0])),
        },
        "rows": {
            k: {**t, "ratio_reference_over_this_median": round(ref / t["median_ms"], 2)}
            for k, t in times.items()
        },
    }


def _time_workload(
    model,
    config,
    a,
    b,
    repeats,
    calib_pairs,
    tile,
    pipeline,
    *,
    compile: bool = True,
    reference: Reference | None = None,
) -> dict:
    n = a.shape[0]
    fns: dict[str, Callable[[], tuple]] = {}
    skipped: dict[str, str] = {}
    build_s: dict[str, float] = {}
    if reference is None:
        reference = reference_network(model, config, serves_default=False)
    previous = reference.network

    def eager_reference():
        with torch.inference_mode():
            flows = previous(torch.cat([a, b]), torch.cat([b, a]))
        return flows[0][:n], flows[0][n:]

    fns["eager_fp32_reference"] = eager_reference
    fns["pytorch_fp32"] = lambda: TorchRunner(model, "fp32")(a, b)
    if cpu_has_fast_bf16():
        fns["pytorch_bf16"] = lambda: TorchRunner(model, "bf16")(a, b)
    else:
        skipped["pytorch_bf16"] = "no bf16 units at this CPU capability"
    if hasattr(model, "encode"):
        jump, step = _staged_calls(model, a, b)
        fns["pytorch_fp32_forward_first"] = lambda: (jump(), None)
        fns["pytorch_fp32_forward_step"] = lambda: (step(), None)
    try:
        if not compile:
            raise _Skip("not asked for (bench model --only runtimes-no-compile)")
        if tile is None:  # inductor took 5-9 min to compile the one-pass shape here
            raise _Skip("compiled on the tiles workload only (minutes of compilation per shape)")
        t0 = time.perf_counter()
        compiled = torch.compile(model.forward_pair)
        with torch.inference_mode():
            compiled(a, b)

        def run_compiled():
            with torch.inference_mode():
                fw, bw = compiled(a, b)
            return fw[0], bw[0]

        run_compiled()
        build_s["torch_compile_fp32"] = round(time.perf_counter() - t0, 1)
        fns["torch_compile_fp32"] = run_compiled
    except _Skip as exc:
        skipped["torch_compile_fp32"] = str(exc)
    except Exception as exc:  # inductor needs a C++ compiler; say why it is absent
        skipped["torch_compile_fp32"] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
    graphs = [("onnxruntime", "fp32"), ("openvino", "fp32")]
    if cpu_has_fast_bf16():
        graphs.append(("openvino", "bf16"))
    else:
        skipped["openvino_bf16"] = "no bf16 units at this CPU capability"
    for runtime, precision in graphs:
        name = f"{runtime}_{precision}"
        if not runtime_available(runtime):
            skipped[name] = f"{runtime} is not installed"
            continue
        try:
            t0 = time.perf_counter()
            runner = GraphRunner(model, config, runtime, precision, check=False)
            runner(a, b)
            build_s[name] = round(time.perf_counter() - t0, 1)
            fns[name] = lambda r=runner: r(a, b)
        except RuntimeUnavailable as exc:
            skipped[name] = str(exc)
    if runtime_available("openvino"):
        try:
            import nncf  # noqa: F401

            t0 = time.perf_counter()
            calib = []
            for c1, c2 in calib_pairs:
                if tile is not None:
                    c1, c2 = (split_tiles(t, tile, pipeline.tile_overlap_cells) for t in (c1, c2))
                calib.append((c1, c2))
            run8 = _int8_runner(model, config, tuple(a.shape), calib)
            run8(a, b)
            build_s["openvino_int8"] = round(time.perf_counter() - t0, 1)
            fns["openvino_int8"] = lambda: run8(a, b)
        except ImportError:
            skipped["openvino_int8"] = "nncf is not installed"
        except Exception as exc:
            skipped["openvino_int8"] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
    else:
        skipped["openvino_int8"] = "openvino is not installed"
    # the flow every variant is held to: the reference's where it carries the served
    # weights, else the served network's own eager fp32 flow (the reference row's
    # difference is then the two networks', not a runtime's)
    ref = eager_reference() if reference.same_weights else fns["pytorch_fp32"]()

    def difference(out):  # a forward-only variant is compared on its forward flow
        return flow_difference((out[0], ref[1] if out[1] is None else out[1]), ref)

    diffs = {k: difference(fn()) for k, fn in fns.items()}
    times = _interleaved(fns, repeats)
    ref_ms = times["eager_fp32_reference"]["median_ms"]
    ref_min = times["eager_fp32_reference"]["min_ms"]
    rows = {}
    for k in fns:
        rows[k] = {
            **times[k],
            "ratio_reference_over_this_median": round(ref_ms / times[k]["median_ms"], 2),
            "ratio_reference_over_this_min": round(ref_min / times[k]["min_ms"], 2),
            "flow_max_abs_diff_cells": round(diffs[k]["max_abs_cells"], 6),
            "flow_mean_abs_diff_cells": round(diffs[k]["mean_abs_cells"], 7),
            "build_s": build_s.get(k),
        }
    versions = {}
    for r in ("openvino", "onnxruntime"):
        if runtime_available(r):
            versions[r] = runtime_version(r)
    return {
        "input_shape": list(a.shape),
        "reference_network": reference.name,
        "flow_differences_to": "eager_fp32_reference"
        if reference.same_weights
        else "pytorch_fp32 (the served network)",
        "rows": rows,
        "skipped": skipped,
        "runtime_versions": versions,
        "fastest_by_min": min(rows, key=lambda k: rows[k]["min_ms"]),
    }
