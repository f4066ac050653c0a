"""Network runtimes (flowcore.model.runtime): forward_pair, the runner selection and its
fallback to PyTorch, the exported graphs against eager fp32, the weights hash of the cache."""

from __future__ import annotations

import copy
from dataclasses import replace

import pytest
import torch

from flowcore.model import ModelConfig, build_model
from flowcore.model import runtime as rt
from flowcore.model.runtime import (
    FallbackRunner,
    GraphRunner,
    RuntimeUnavailable,
    TorchRunner,
    check_input,
    make_runner,
    resolve_runtime,
    weights_sha256,
)

CFG = ModelConfig(width_mult=0.25, reduced_field=True)
SHAPE = (2, 5, 64, 64)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(CFG).eval()


def _ref(model, a, b):
    n = a.shape[0]
    with torch.inference_mode():
        flows = model(torch.cat([a, b]), torch.cat([b, a]))
    return flows[0][:n], flows[0][n:]


def test_forward_pair_is_both_directions_of_forward(model):
    a, b = check_input(SHAPE)
    with torch.inference_mode():
        fw, bw = model.forward_pair(a, b)
    want_fw, want_bw = _ref(model, a, b)
    assert len(fw) == len(bw) == 4  # strides 4 .. 32
    torch.testing.assert_close(fw[0], want_fw, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(bw[0], want_bw, rtol=1e-4, atol=1e-5)


def test_torch_runner_is_forward_pair(model):
    a, b = check_input(SHAPE)
    fw, bw = TorchRunner(model)(a, b)
    want_fw, want_bw = _ref(model, a, b)
    torch.testing.assert_close(fw, want_fw, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(bw, want_bw, rtol=1e-4, atol=1e-5)


def test_weights_hash_follows_the_values_not_the_object(model):
    h = weights_sha256(model)
    twin = copy.deepcopy(model)
    assert weights_sha256(twin) == h
    nchw = build_model(CFG, channels_last=False)
    nchw.load_state_dict(model.state_dict())
    assert weights_sha256(nchw) == h  # memory layout is not part of the weights
    with torch.no_grad():
        next(twin.parameters())[0].add_(1e-3)
    assert weights_sha256(twin) != h


def test_unknown_runtime_is_refused():
    with pytest.raises(ValueError, match="tensorrt"):
        resolve_runtime("tensorrt")


def test_auto_is_the_measured_default_and_needs_nothing_installed(monkeypatch):
    monkeypatch.setattr(rt, "runtime_available", lambda name: name == "pytorch")
    assert resolve_runtime("auto") == rt.AUTO_RUNTIME == "pytorch"
    assert isinstance(make_runner(build_model(CFG), CFG, runtime="auto"), TorchRunner)


def test_absent_runtime_falls_back_to_pytorch_and_says_why(model, monkeypatch):
    monkeypatch.setitem(rt._MODULES, "openvino", "no_such_module_for_flowviz_tests")
    runner = make_runner(model, CFG, runtime="openvino")
    assert isinstance(runner, FallbackRunner)
    assert runner.name == "pytorch-eager"
    assert "not installed" in runner.fallback_reason
    info = runner.describe()
    assert info["requested_runtime"] == "openvino" and info["runtime"] == "pytorch-eager"
    a, b = check_input(SHAPE)
    fw, _ = runner(a, b)
    torch.testing.assert_close(fw, _ref(model, a, b)[0], rtol=1e-4, atol=1e-5)


def test_pytorch_runtime_is_plain_eager(model):
    runner = make_runner(model, CFG, runtime="pytorch", precision="fp32")
    assert isinstance(runner, TorchRunner)
    assert runner.describe() == {"runtime": "pytorch-eager", "precision": "fp32"}


def _graph_runtimes():
    return [r for r in ("openvino", "onnxruntime") if rt.runtime_available(r)]


@pytest.mark.parametrize("runtime", ["openvino", "onnxruntime"])
def test_graph_that_fails_its_check_falls_back(model, runtime, monkeypatch, tmp_path):
    if not rt.runtime_available(runtime):
        pytest.skip(f"{runtime} not installed")
    monkeypatch.setitem(rt.CHECK_MAX_ABS_CELLS, "fp32", -1.0)  # nothing can pass
    runner = make_runner(model, CFG, runtime=runtime, cache_root=tmp_path)
    a, b = check_input(SHAPE, seed=3)
    fw, _ = runner(a, b)
    assert runner.name == "pytorch-eager"
    assert "differs from PyTorch eager fp32" in runner.fallback_reason
    torch.testing.assert_close(fw, _ref(model, a, b)[0], rtol=1e-4, atol=1e-5)


def test_graph_that_fails_to_build_falls_back(model, monkeypatch, tmp_path):
    def broken(runner, shape):
        raise OSError("disk on fire")

    monkeypatch.setitem(rt._BUILDERS, "onnxruntime", broken)
    monkeypatch.setattr(rt, "runtime_available", lambda name: True)
    runner = make_runner(model, CFG, runtime="onnxruntime", cache_root=tmp_path)
    assert isinstance(runner.primary, GraphRunner)
    with pytest.raises(RuntimeUnavailable, match="disk on fire"):
        runner.primary(*check_input(SHAPE))
    a, b = check_input(SHAPE)
    fw, _ = runner(a, b)
    assert runner.name == "pytorch-eager" and "disk on fire" in runner.fallback_reason
    torch.testing.assert_close(fw, _ref(model, a, b)[0], rtol=1e-4, atol=1e-5)


@pytest.mark.numerics
@pytest.mark.parametrize("runtime", ["openvino", "onnxruntime"])
def test_graph_matches_eager_fp32_and_is_cached_by_weights(model, runtime, tmp_path):
    if not rt.runtime_available(runtime):
        pytest.skip(f"{runtime} not installed")
    runner = make_runner(model, CFG, runtime=runtime, cache_root=tmp_path, threads=1)
    a, b = check_input(SHAPE, seed=5)
    fw, bw = runner(a, b)
    assert runner.name == runtime, runner.fallback_reason
    want_fw, want_bw = _ref(model, a, b)
    torch.testing.assert_close(fw, want_fw, rtol=0, atol=1e-3)
    torch.testing.assert_close(bw, want_bw, rtol=0, atol=1e-3)
    assert runner.describe()["check"]["max_abs_cells"] <= rt.CHECK_MAX_ABS_CELLS["fp32"]
    # the graph lies under a key naming the runtime, its version and the weights
    (entry,) = list(tmp_path.iterdir())
    assert entry.name.startswith(f"{runtime}-{rt.runtime_version(runtime)}-fp32-")
    assert entry.name.endswith(weights_sha256(model)[:16])
    files = sorted(p.name for p in entry.iterdir() if p.is_file())
    assert any("64x64" in f for f in files)
    # other weights: another key, another graph
    other = copy.deepcopy(model)
    with torch.no_grad():
        for p in other.parameters():
            p.mul_(0.5)
    make_runner(other, CFG, runtime=runtime, cache_root=tmp_path, threads=1)(a, b)
    assert len(list(tmp_path.iterdir())) == 2


@pytest.mark.numerics
def test_pipeline_on_openvino_matches_pytorch(monkeypatch, tmp_path):
    if not rt.runtime_available("openvino"):
        pytest.skip("openvino not installed")
    monkeypatch.setenv("FLOWVIZ_CACHE", str(tmp_path))
    from flowcore.pipeline import FlowPipeline

    pipe = FlowPipeline.untrained(CFG, tile_cells=64)
    x1, x2 = check_input((1, 5, 112, 112), seed=2)
    want = pipe.infer(x1, x2)
    ov_pipe = replace(pipe, runtime="openvino", runners=rt.RunnerCache())
    got = ov_pipe.infer(x1, x2)
    assert ov_pipe.runtime_info()["runtime"] == "openvino"
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=0, atol=1e-3)
    # a copy with other loss weights reuses the runner (no second graph build)
    again = ov_pipe.with_loss_config(replace(ov_pipe.loss_config, w_data=2.0))
    assert again.runner() is ov_pipe.runner()
