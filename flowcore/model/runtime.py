"""Where the network runs on a CPU: PyTorch eager, OpenVINO or ONNX Runtime.

A *runner* maps two batches of grids to the finest flows of both directions::

    runner(x1, x2) -> (flow_2_from_1, flow_1_from_2), each (N, 2, ceil(H/4), ceil(W/4))

in input-grid cells, float32 (``FlowNetC.forward_pair``'s finest level). Graph runtimes
(OpenVINO, ONNX Runtime) get a graph exported at run time from the weights in memory (the
shipped checkpoint or a finetuned copy; never downloaded), with the correlation written as
one matmul and one gather (``correlation_window_gather``, which exports as it is), one graph
per input shape, cached on disk under ``$FLOWVIZ_CACHE/runtime`` with a key of the weights'
sha256, the runtime's version, the precision and the shape. Every graph is checked against
PyTorch eager float32 on a fixed random input the first time it is built in a process;
a graph runtime that is not installed, fails to build or fails the check is replaced by
PyTorch eager (:class:`FallbackRunner`), which says why in ``fallback_reason``.

Measured (docs/model.md, ``flowviz bench model --only runtimes --json``): on the shipped
network no graph runtime beat PyTorch eager with ``forward_pair`` by more than the noise, so
"auto" is PyTorch; the graph runtimes stay selectable (optional imports) and checked.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import logging
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from flowcore.model.config import ModelConfig

log = logging.getLogger("flowcore.runtime")

Tensor = torch.Tensor
PairFlows = tuple[Tensor, Tensor]

RUNTIMES = ("pytorch", "openvino", "onnxruntime")
# runtime name -> the Python module that provides it (optional imports)
_MODULES = {"openvino": "openvino", "onnxruntime": "onnxruntime"}
# largest |flow - eager fp32 flow| (cells) a graph may show on the check input, by precision;
# for bf16 also the mean (bf16 keeps 8 bits of mantissa: measured 0.005 mean, 0.05 max)
CHECK_MAX_ABS_CELLS = {"fp32": 1e-3, "bf16": 0.5}
CHECK_MEAN_ABS_CELLS = {"fp32": 1e-4, "bf16": 0.05}
EXPORT_VERSION = 1  # bump when the exported graph changes (part of the cache key)


class RuntimeUnavailable(RuntimeError):
    """A graph runtime is not installed, cannot build the graph, or fails the check."""


def runtime_available(runtime: str) -> bool:
    """Whether ``runtime`` can be imported here (PyTorch always)."""
    if runtime == "pytorch":
        return True
    try:
        importlib.import_module(_MODULES[runtime])
    except (ImportError, KeyError, OSError):
        return False
    return True


def runtime_version(runtime: str) -> str:
    if runtime == "pytorch":
        return torch.__version__
    return importlib.metadata.version(_MODULES[runtime])


# What "auto" runs: the fastest runtime of `flowviz bench model --only runtimes` that keeps
# the flow (docs/model.md): PyTorch eager with forward_pair. OpenVINO and ONNX Runtime fp32
# were no faster than it on this network (its passes are oneDNN convolutions either way);
# int8 moved the flow by a cell on average.
AUTO_RUNTIME = "pytorch"


def resolve_runtime(runtime: str) -> str:
    """``"auto"`` -> the measured default (:data:`AUTO_RUNTIME`); any other name is
    returned as it is after checking it is known."""
    if runtime == "auto":
        return AUTO_RUNTIME
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be auto or one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime


def weights_sha256(model: torch.nn.Module) -> str:
    """sha256 over the model's state dict (names, dtypes, shapes, values) in key order: the
    same for the same weights whatever file or copy they came from."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        shape = t.shape
        t = t.detach().cpu().clone(memory_format=torch.contiguous_format).reshape(-1)
        h.update(f"{name}:{t.dtype}:{tuple(shape)};".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


# -- PyTorch eager -------------------------------------------------------------------------
@dataclass
class TorchRunner:
    """``model.forward_pair`` under ``torch.inference_mode`` (and bf16 autocast)."""

    model: torch.nn.Module
    precision: str = "fp32"
    name: str = "pytorch-eager"
    fallback_reason: str | None = None

    def __call__(self, x1: Tensor, x2: Tensor) -> PairFlows:
        with (
            torch.inference_mode(),
            torch.autocast(x1.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16"),
        ):
            if hasattr(self.model, "forward_pair"):
                fw, bw = self.model.forward_pair(x1, x2)
            else:  # any other flow network: both directions as one batch
                n = x1.shape[0]
                flows = self.model(torch.cat([x1, x2]), torch.cat([x2, x1]))
                fw, bw = [f[:n] for f in flows], [f[n:] for f in flows]
        return fw[0].float(), bw[0].float()

    def describe(self) -> dict:
        return {"runtime": self.name, "precision": self.precision}


# -- graph runtimes ------------------------------------------------------------------------
class _PairGraph(torch.nn.Module):
    """What is exported: (x1, x2) -> finest flows of both directions."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x1: Tensor, x2: Tensor) -> PairFlows:
        fw, bw = self.model.forward_pair(x1, x2)
        return fw[0], bw[0]


def exportable_copy(model: torch.nn.Module, config: ModelConfig) -> torch.nn.Module:
    """The same network and weights, NCHW, with the export-friendly correlation."""
    from flowcore.model.correlation import correlation_window_gather
    from flowcore.model.flownetc import build_model

    copy = build_model(config, correlation_fn=correlation_window_gather, channels_last=False)
    copy.load_state_dict(model.state_dict())
    return _PairGraph(copy.float().eval()).eval()


def check_input(shape: tuple[int, ...], *, seed: int = 0) -> tuple[Tensor, Tensor]:
    """Fixed sparse random grids (~10 % occupied cells) of ``shape`` for the check."""
    gen = torch.Generator().manual_seed(seed)
    n = shape[0]
    big = (2 * n, *shape[1:])
    occ = (torch.rand(big[0], 1, *big[2:], generator=gen) < 0.1).float()
    x = torch.rand(big, generator=gen) * occ
    return x[:n].contiguous(), x[n:].contiguous()


def flow_difference(got: PairFlows, want: PairFlows) -> dict[str, float]:
    """max and mean |got - want| over both directions, in cells."""
    d = torch.cat([(g.float() - w.float()).abs().flatten() for g, w in zip(got, want, strict=True)])
    return {"max_abs_cells": float(d.max()), "mean_abs_cells": float(d.mean())}


@dataclass
class GraphRunner:
    """One compiled graph per input shape, built on first use (from the disk cache when
    there), each checked against eager float32 once."""

    model: torch.nn.Module
    config: ModelConfig
    runtime: str
    precision: str = "fp32"
    cache_root: Path | None = None
    threads: int | None = None
    check: bool = True
    fallback_reason: str | None = None
    _compiled: dict = field(default_factory=dict, repr=False)
    _key: str | None = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    last_check: dict | None = None

    def __post_init__(self):
        if self.runtime not in _MODULES:
            raise ValueError(f"not a graph runtime: {self.runtime!r}")
        if not runtime_available(self.runtime):
            raise RuntimeUnavailable(f"{self.runtime} is not installed")
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be fp32 or bf16, got {self.precision!r}")
        if self.runtime == "onnxruntime" and self.precision != "fp32":
            raise RuntimeUnavailable("onnxruntime runs this graph in fp32 only")

    @property
    def name(self) -> str:
        return self.runtime

    def describe(self) -> dict:
        return {
            "runtime": self.runtime,
            "runtime_version": runtime_version(self.runtime),
            "precision": self.precision,
            "check": self.last_check,
        }

    def key(self) -> str:
        if self._key is None:
            self._key = "-".join(
                [
                    self.runtime,
                    runtime_version(self.runtime),
                    self.precision,
                    f"export{EXPORT_VERSION}",
                    weights_sha256(self.model)[:16],
                ]
            )
        return self._key

    def __call__(self, x1: Tensor, x2: Tensor) -> PairFlows:
        shape = tuple(x1.shape)
        with self._lock:
            fn = self._compiled.get(shape)
            if fn is None:
                fn = self._build(shape)
                self._compiled[shape] = fn
        a = x1.detach().float().contiguous().cpu().numpy()
        b = x2.detach().float().contiguous().cpu().numpy()
        fw, bw = fn(a, b)
        return torch.from_numpy(np.ascontiguousarray(fw)), torch.from_numpy(
            np.ascontiguousarray(bw)
        )

    def _build(self, shape: tuple[int, ...]) -> Callable:
        try:
            fn = _BUILDERS[self.runtime](self, shape)
        except RuntimeUnavailable:
            raise
        except Exception as exc:  # a runtime's own errors: export, conversion, compilation
            raise RuntimeUnavailable(
                f"{self.runtime} could not build the graph for {shape}: {type(exc).__name__}: "
                f"{str(exc).splitlines()[0] if str(exc) else ''}"
            ) from exc
        if self.check:
            a, b = check_input(shape)
            want = TorchRunner(self.model, "fp32")(a, b)
            got = fn(a.numpy(), b.numpy())
            diff = flow_difference(tuple(torch.from_numpy(np.asarray(g)) for g in got), want)
            self.last_check = {"shape": list(shape), **diff}
            if not (
                diff["max_abs_cells"] <= CHECK_MAX_ABS_CELLS[self.precision]
                and diff["mean_abs_cells"] <= CHECK_MEAN_ABS_CELLS[self.precision]
            ):
                raise RuntimeUnavailable(
                    f"{self.runtime} {self.precision} differs from PyTorch eager fp32 by "
                    f"{diff['max_abs_cells']:.3g} cells at most, {diff['mean_abs_cells']:.3g} "
                    f"on average (allowed {CHECK_MAX_ABS_CELLS[self.precision]}, "
                    f"{CHECK_MEAN_ABS_CELLS[self.precision]})"
                )
        return fn

    def _cache_dir(self) -> Path:
        if self.cache_root is not None:
            root = Path(self.cache_root)
        else:
            from flowcore.paths import cache_dir

            root = cache_dir() / "runtime"
        d = root / self.key()
        d.mkdir(parents=True, exist_ok=True)
        return d

    def _threads(self) -> int:
        return int(self.threads or torch.get_num_threads())


def _shape_name(shape: tuple[int, ...]) -> str:
    return "x".join(str(s) for s in shape)


def _export_example(shape: tuple[int, ...]) -> tuple[Tensor, Tensor]:
    return check_input(shape, seed=1)


def _build_openvino(r: GraphRunner, shape: tuple[int, ...]) -> Callable:
    import openvino as ov

    core = ov.Core()
    d = r._cache_dir()
    xml = d / f"pair_{_shape_name(shape)}.xml"
    if xml.is_file():
        om = core.read_model(str(xml))
    else:
        with torch.no_grad():
            om = ov.convert_model(
                exportable_copy(r.model, r.config), example_input=_export_example(shape)
            )
        tmp = xml.with_name(f".{xml.stem}.{threading.get_ident()}.xml")
        ov.save_model(om, str(tmp), compress_to_fp16=False)
        tmp.with_suffix(".bin").replace(xml.with_suffix(".bin"))
        tmp.replace(xml)
    props = {
        "INFERENCE_PRECISION_HINT": "bf16" if r.precision == "bf16" else "f32",
        "INFERENCE_NUM_THREADS": r._threads(),
        "PERFORMANCE_HINT": "LATENCY",
        "CACHE_DIR": str(d / "compiled"),
    }
    compiled = core.compile_model(om, "CPU", props)
    request = compiled.create_infer_request()
    lock = threading.Lock()

    def run(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with lock:  # one request: calls from several threads take turns
            out = request.infer([a, b])
            return np.array(out[0]), np.array(out[1])

    return run


def _build_onnxruntime(r: GraphRunner, shape: tuple[int, ...]) -> Callable:
    import onnxruntime as ort

    path = r._cache_dir() / f"pair_{_shape_name(shape)}.onnx"
    if not path.is_file():
        tmp = path.with_name(f".{path.stem}.{threading.get_ident()}.onnx")
        with torch.no_grad():
            torch.onnx.export(
                exportable_copy(r.model, r.config),
                _export_example(shape),
                str(tmp),
                opset_version=17,
                dynamo=False,
                input_names=["x1", "x2"],
                output_names=["flow_fw", "flow_bw"],
            )
        tmp.replace(path)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = r._threads()
    opts.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def run(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fw, bw = session.run(None, {"x1": a, "x2": b})
        return fw, bw

    return run


_BUILDERS: dict[str, Callable[[GraphRunner, tuple[int, ...]], Callable]] = {
    "openvino": _build_openvino,
    "onnxruntime": _build_onnxruntime,
}


# -- selection -----------------------------------------------------------------------------
@dataclass
class FallbackRunner:
    """``primary`` until it raises :class:`RuntimeUnavailable`, then PyTorch eager for good
    (same precision), with the reason kept in ``fallback_reason`` and logged once."""

    requested: str
    primary: GraphRunner | None
    fallback: TorchRunner
    fallback_reason: str | None = None

    @property
    def active(self) -> GraphRunner | TorchRunner:
        if self.primary is None or self.fallback_reason is not None:
            return self.fallback
        return self.primary

    @property
    def name(self) -> str:
        return self.active.name

    @property
    def precision(self) -> str:
        return self.active.precision

    def __call__(self, x1: Tensor, x2: Tensor) -> PairFlows:
        if self.primary is not None and self.fallback_reason is None:
            try:
                return self.primary(x1, x2)
            except RuntimeUnavailable as exc:
                self.fallback_reason = str(exc)
                log.warning("network runtime: falling back to PyTorch eager: %s", exc)
        return self.fallback(x1, x2)

    def describe(self) -> dict:
        out = dict(self.active.describe())
        out["requested_runtime"] = self.requested
        out["fallback_reason"] = self.fallback_reason
        return out


Runner = TorchRunner | GraphRunner | FallbackRunner


def make_runner(
    model: torch.nn.Module,
    config: ModelConfig,
    *,
    runtime: str = "auto",
    precision: str = "fp32",
    cache_root: Path | None = None,
    threads: int | None = None,
) -> Runner:
    """The runner for ``runtime`` ("auto", "pytorch", "openvino", "onnxruntime") at
    ``precision`` ("fp32" | "bf16"); a graph runtime comes wrapped in a
    :class:`FallbackRunner`, so a missing or failing one ends in PyTorch eager."""
    runtime = resolve_runtime(runtime)
    if precision not in ("fp32", "bf16"):
        raise ValueError(f"precision must be fp32 or bf16, got {precision!r}")
    torch_runner = TorchRunner(model, precision)
    if runtime == "pytorch":
        return torch_runner
    try:
        graph = GraphRunner(
            model, config, runtime, precision, cache_root=cache_root, threads=threads
        )
    except RuntimeUnavailable as exc:
        log.warning("network runtime: %s; PyTorch eager instead", exc)
        return FallbackRunner(runtime, None, torch_runner, fallback_reason=str(exc))
    return FallbackRunner(runtime, graph, torch_runner)


class RunnerCache:
    """Runners per (model object, runtime, precision), shared by the copies of a pipeline
    (``dataclasses.replace`` passes the same cache along), so that changing the loss
    weights does not rebuild a graph. Entries hold the model weakly."""

    def __init__(self):
        self._lock = threading.Lock()
        self._entries: dict[tuple[int, str, str], tuple[weakref.ref, Runner]] = {}

    def get(self, model: torch.nn.Module, make: Callable[[], Runner], *key: str) -> Runner:
        k = (id(model), *key)
        with self._lock:
            hit = self._entries.get(k)
            if hit is not None and hit[0]() is model:
                return hit[1]
            runner = make()
            self._entries = {
                kk: v for kk, v in self._entries.items() if v[0]() is not None and kk != k
            }
            self._entries[k] = (weakref.ref(model), runner)
            return runner
