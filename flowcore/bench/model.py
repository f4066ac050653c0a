"""``flowviz bench model``: FlowNetC forward time per frame pair, against the plain reference.

For each Table I configuration (id1-id3: the full net, blur and losses being training
matters; id4: reduced field; id5: reduced field + half resolution), on one 400 x 400 pair
with 5 layers, batch 1, all in one process on the same random weights and grids:

- ``tuned_ms``: the shipped path: fast correlation, NHWC convolutions,
  ``torch.inference_mode``, float32;
- ``bf16_autocast_ms``: the same under ``torch.autocast("cpu", torch.bfloat16)`` (AMX /
  AVX-512 BF16 where the CPU has them), with its largest deviation from float32;
- ``reference_ms``: the plain reference, nothing tuned: the Python-loop correlation
  (``correlation_reference``), NCHW, ``torch.no_grad`` (no inference mode), float32,
  default threads; fewer repeats since it is slow;

then the formulations of the correlation alone at the real size (conv3 features of a
400 x 400 grid, (1, 256 w, 50, 50)), an id4 width sweep, and one finetune step (forward of
both directions as one batch, loss, backward, Adam step) with the project's objective
(``flowcore.losses.compute_losses``) where it exists, else a self-contained photometric
warp L1 loss; the result names which. Widths come from ``flowcore/configs/id{1..5}.yaml``
(``model:`` section) where those exist, else ModelConfig defaults, and the result says so.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from flowcore.model import CORRELATION_METHODS, ModelConfig, build_model, correlation_reference
from flowcore.model.flownetc import scaled_channels

GRID_SIZE = 400
IN_CHANNELS = 5
TARGET_MS = 150.0  # the goal for id4, one pair on this 2-core CPU
# Table I: Id -> (reduced field R, half resolution H); blur (B) and losses (M) do not change the net.
TABLE_I = {
    "id1": (False, False),
    "id2": (False, False),
    "id3": (False, False),
    "id4": (True, False),
    "id5": (True, True),
}
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


SECTIONS = ("configs", "runtimes", "runtimes-no-compile")


def run(*, repeats: int = 5, only: str | None = None) -> dict:
    """Median forward ms per pair for id1-id5, tuned and reference, plus a finetune step,
    and the runtime table of the shipped network (:mod:`flowcore.bench.runtimes`).

    ``only``: "configs" (the Table I networks, widths, correlations, finetune step),
    "runtimes", or "runtimes-no-compile" (without ``torch.compile``, whose compilation
    takes minutes); None runs configs and runtimes. Returns a JSON-ready dict; all times are medians of
    ``repeats`` timed calls after warm-up.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if only is not None and only not in SECTIONS:
        raise ValueError(f"only must be one of {', '.join(SECTIONS)}, got {only!r}")
    out: dict = {}
    if only in (None, "configs"):
        out.update(_run_configs(repeats))
    if only in (None, "runtimes", "runtimes-no-compile"):
        from flowcore.bench.runtimes import time_runtimes

        out["runtimes"] = time_runtimes(repeats=repeats, compile=only != "runtimes-no-compile")
        out["runtime"] = "per row: runtimes.workloads.*.rows (configs: pytorch-eager)"
        out["precision"] = "per row (fp32 unless the row says bf16 / int8)"
        tiles = out["runtimes"]["workloads"]["tiles"]
        out["runtime_default"] = tiles["fastest_by_min"]
    return out


def _run_configs(repeats: int) -> dict:
    torch.manual_seed(0)
    gflops_before = _matmul_gflops()
    g1, g2 = _grids(1, GRID_SIZE, IN_CHANNELS)
    configs, source = _table_configs()
    per_config: dict[str, dict] = {}
    measured: dict[ModelConfig, str] = {}
    for name, cfg in configs.items():
        if cfg in measured:  # id2/id3 are id1's network: same numbers, say so
            per_config[name] = {**per_config[measured[cfg]], "same_network_as": measured[cfg]}
            continue
        _log(f"{name}: {cfg}")
        per_config[name] = _time_config(cfg, g1, g2, repeats)
        measured[cfg] = name
    id4 = configs["id4"]
    widths = {}
    for w in (1.0, 0.5, 0.25):
        cfg = ModelConfig(**{**_fields(id4), "width_mult": w})
        if cfg == id4:
            widths[str(w)] = {
                k: per_config["id4"][k] for k in ("tuned_ms", "bf16_autocast_ms", "params")
            }
            continue
        _log(f"id4 width {w}")
        widths[str(w)] = _time_config(cfg, g1, g2, repeats, reference=False)
    correlation_ms = _time_correlations(configs["id4"], repeats)
    finetune = _time_finetune(configs["id4"], g1, g2, max(1, repeats // 2))
    return {
        "grid": [GRID_SIZE, GRID_SIZE],
        "in_channels": IN_CHANNELS,
        "batch": 1,
        "repeats": repeats,
        "reference_repeats": _ref_repeats(repeats),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        # the headline figures ("tuned_ms") are fp32; "bf16_autocast_ms" beside them
        "bf16": False,
        "precision": "fp32 (and bf16 autocast in bf16_autocast_ms)",
        "config_source": source,
        "configs": per_config,
        "target_ms_id4": TARGET_MS,
        "target_met_id4": per_config["id4"]["tuned_ms"] <= TARGET_MS,
        "target_met_id4_bf16_autocast": per_config["id4"]["bf16_autocast_ms"] <= TARGET_MS,
        "id4_width_sweep": widths,
        "correlation_ms": correlation_ms,
        "finetune_step": finetune,
        # Load from other processes shows here: a quiet 2-core machine gives ~300.
        "matmul_gflops_before_after": [gflops_before, _matmul_gflops()],
    }


def _matmul_gflops() -> float:
    """float32 GFLOP/s of a 1024^2 matmul (median of 9): how busy the machine is now."""
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    a @ b
    times = []
    for _ in range(9):
        t0 = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t0)
    return round(2 * 1024**3 / float(np.median(times)) / 1e9, 1)


def _log(msg: str) -> None:
    print(f"bench model: {msg}", file=sys.stderr)


def _ref_repeats(repeats: int) -> int:
    return max(1, min(3, repeats))


def _fields(cfg: ModelConfig) -> dict:
    return {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}


def _table_configs() -> tuple[dict[str, ModelConfig], dict[str, str]]:
    """ModelConfig per Table I id: its R/H switches, overridden by the shipped YAML's
    ``model:`` section where ``flowcore/configs/<id>.yaml`` exists."""
    import yaml

    configs, source = {}, {}
    for name, (reduced, half) in TABLE_I.items():
        path = CONFIG_DIR / f"{name}.yaml"
        fields = {"reduced_field": reduced, "half_res": half}
        if path.is_file():
            data = yaml.safe_load(path.read_text()) or {}
            model = data.get("model") if isinstance(data, dict) else None
            try:
                configs[name] = ModelConfig.from_dict({**fields, **(model or {})})
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{path}: model section: {exc}") from None
            source[name] = str(path) if model else f"{path} (no model section: Table I switches)"
        else:
            configs[name] = ModelConfig(**fields)
            source[name] = "ModelConfig defaults + Table I switches (no shipped config file)"
    return configs, source


def _grids(b: int, size: int, c: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Sparse random grid maps (~10 % occupied cells), as the network sees normalised layers."""
    gen = torch.Generator().manual_seed(0)
    occ = (torch.rand(2 * b, 1, size, size, generator=gen) < 0.1).float()
    layers = torch.rand(2 * b, c, size, size, generator=gen) * occ
    return layers[:b].contiguous(), layers[b:].contiguous()


def _interleaved_ms(
    variants: dict[str, tuple[Callable[[], object], int]],
) -> dict[str, dict[str, float]]:
    """Median and min ms per variant, timed round-robin so that load from other processes
    on the machine falls on all variants alike. variants: name -> (fn, repeats)."""
    for fn, _ in variants.values():
        fn()  # warm-up: oneDNN primitive creation, allocator
    times: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(max(n for _, n in variants.values())):
        for name, (fn, n) in variants.items():
            if r < n:
                t0 = time.perf_counter()
                fn()
                times[name].append((time.perf_counter() - t0) * 1e3)
    return {
        n: {"median": round(float(np.median(t)), 2), "min": round(min(t), 2)}
        for n, t in times.items()
    }


def _bf16(fn: Callable[[], object]) -> Callable[[], object]:
    def wrapped():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return fn()

    return wrapped


def _max_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return round(
        max(float((x.float() - y.float()).abs().max()) for x, y in zip(a, b, strict=True)), 6
    )


def _time_config(cfg: ModelConfig, g1, g2, repeats: int, *, reference: bool = True) -> dict:
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    out: dict = {"model": _fields(cfg), "params": sum(p.numel() for p in model.parameters())}
    tuned = _inference(lambda: model(g1, g2))
    variants = {"tuned": (tuned, repeats), "bf16_autocast": (_bf16(tuned), repeats)}
    if reference:
        ref = build_model(cfg, correlation_fn=correlation_reference, channels_last=False).eval()
        ref.load_state_dict(model.state_dict())  # same weights, plain NCHW layout

        def plain():
            with torch.no_grad():  # no inference_mode: the plain eager path
                return ref(g1, g2)

        variants["reference"] = (plain, _ref_repeats(repeats))
    flows = {name: fn() for name, (fn, _) in variants.items()}
    for name, t in _interleaved_ms(variants).items():
        out[f"{name}_ms"] = t["median"]
        out[f"{name}_min_ms"] = t["min"]
    out["bf16_max_abs_diff_cells"] = _max_diff(flows["tuned"], flows["bf16_autocast"])
    if reference:
        out["reference_max_abs_diff_cells"] = _max_diff(flows["tuned"], flows["reference"])
        out["ratio_reference_over_tuned"] = round(out["reference_ms"] / out["tuned_ms"], 2)
        out["ratio_reference_over_bf16"] = round(out["reference_ms"] / out["bf16_autocast_ms"], 2)
    return out


def _inference(fn: Callable[[], object]) -> Callable[[], object]:
    def wrapped():
        with torch.inference_mode():
            return fn()

    return wrapped


def _time_correlations(cfg: ModelConfig, repeats: int) -> dict:
    """Each correlation formulation on conv3-sized features of the 400 x 400 grid."""
    c = scaled_channels(256, cfg.width_mult)
    side = GRID_SIZE // 8
    gen = torch.Generator().manual_seed(1)
    f1, f2 = (torch.randn(1, c, side, side, generator=gen) for _ in range(2))
    result: dict = {
        "features": [1, c, side, side],
        "max_displacement": cfg.max_displacement,
        "stride": cfg.corr_stride,
    }
    variants = {}
    for name, fn in CORRELATION_METHODS.items():
        slow = name in ("reference_shifted_products", "unfold_chunked")
        call = partial(fn, f1, f2, max_displacement=cfg.max_displacement, stride=cfg.corr_stride)
        variants[name] = (_inference(call), _ref_repeats(repeats) if slow else repeats)
    _log("correlation formulations")
    for name, t in _interleaved_ms(variants).items():
        result[f"{name}_ms"] = t["median"]
        result[f"{name}_min_ms"] = t["min"]
    return result


def _time_finetune(cfg: ModelConfig, g1, g2, repeats: int) -> dict:
    """One training step on one pair, both directions batched as the pipeline does."""
    torch.manual_seed(0)
    model = build_model(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-5)
    loss_fn, loss_name = _loss()
    parts: dict[str, list[float]] = {
        "forward": [],
        "loss": [],
        "backward": [],
        "optimizer": [],
        "total": [],
    }

    def step() -> dict[str, float]:
        t0 = time.perf_counter()
        flows = model(torch.cat([g1, g2]), torch.cat([g2, g1]))
        t1 = time.perf_counter()
        loss = loss_fn(g1, g2, [f[:1] for f in flows], [f[1:] for f in flows])
        t2 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        return {
            "forward": t1 - t0,
            "loss": t2 - t1,
            "backward": t3 - t2,
            "optimizer": t4 - t3,
            "total": t4 - t0,
        }

    _log(f"finetune step with {loss_name}")
    step()  # warm-up
    for _ in range(repeats):
        for k, v in step().items():
            parts[k].append(v * 1e3)
    return {
        "model": _fields(cfg),
        "loss": loss_name,
        "repeats": repeats,
        **{f"{k}_ms": round(float(np.median(v)), 1) for k, v in parts.items()},
    }


def _loss() -> tuple[Callable, str]:
    """The project's objective if ``flowcore.losses.compute_losses`` exists, else warp L1."""
    try:
        from flowcore.grid.spec import GridSpec
        from flowcore.losses import LossConfig, compute_losses
    except ImportError:
        return _warp_l1, "photometric warp L1 (bench-local; flowcore.losses.compute_losses absent)"
    spec, config = GridSpec(), LossConfig()

    def objective(g1, g2, flows_fw, flows_bw):
        occ1, occ2 = (g1[:, :1] > 0).float(), (g2[:, :1] > 0).float()  # layer 0: reflections
        return compute_losses(
            g1, g2, flows_fw, flows_bw, occupancy_1=occ1, occupancy_2=occ2, config=config, spec=spec
        ).total

    return objective, "flowcore.losses.compute_losses (LossConfig defaults)"


def _warp_l1(g1, g2, flows_fw, flows_bw) -> torch.Tensor:
    """Mean |grid_a - grid_b warped by the finest flow| over both directions."""
    total = g1.new_zeros(())
    for a, b, flows in ((g1, g2, flows_fw), (g2, g1, flows_bw)):
        flow = F.interpolate(flows[0], size=a.shape[-2:], mode="bilinear", align_corners=False)
        h, w = a.shape[-2:]
        ys, xs = torch.meshgrid(
            torch.arange(h, dtype=a.dtype), torch.arange(w, dtype=a.dtype), indexing="ij"
        )
        col, row = xs + flow[:, 0], ys + flow[:, 1]  # channel 0 = d_col, 1 = d_row (DESIGN.md)
        grid = torch.stack([2 * col / (w - 1) - 1, 2 * row / (h - 1) - 1], dim=-1)
        total = total + (a - F.grid_sample(b, grid, align_corners=True)).abs().mean()
    return total
