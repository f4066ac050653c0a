"""The network reads its inputs blurred as in training (``input_blur_sigma_cells``, recorded
in the checkpoint), on every path to it; the rest of the pipeline keeps the sharp grids."""

from __future__ import annotations

import pytest
import torch

from flowcore.model import ModelConfig, build_model
from flowcore.pipeline import FlowPipeline
from flowcore.train.blur import blur_layers
from flowcore.train.checkpoint import CheckpointError, save_checkpoint

CONFIG = ModelConfig(width_mult=0.125, reduced_field=True, max_displacement=4)


def _model():
    torch.manual_seed(0)
    model = build_model(CONFIG)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.1)
    return model.eval()


def _grids():
    torch.manual_seed(1)
    x = (torch.rand(1, 5, 96, 96) > 0.9).float() * torch.rand(1, 5, 96, 96)
    return x, torch.roll(x, shifts=(3, -2), dims=(-2, -1))


def test_the_network_sees_the_blurred_layers_on_every_path():
    model = _model()
    x1, x2 = _grids()
    blurred = FlowPipeline(model=model, model_config=CONFIG, input_blur_sigma_cells=2.0)
    sharp = FlowPipeline(model=model, model_config=CONFIG)
    fw, bw = blurred.infer(x1, x2)
    fw_ref, bw_ref = sharp.infer(blur_layers(x1, 2.0), blur_layers(x2, 2.0))
    torch.testing.assert_close(fw, fw_ref)
    torch.testing.assert_close(bw, bw_ref)
    assert not torch.allclose(fw, sharp.infer(x1, x2)[0])  # the blur does change the flow
    # the staged path (the app's) blurs too
    assert blurred.staged()
    fw_staged, back = blurred.network_flows(x1, x2, defer_backward=True)
    torch.testing.assert_close(fw_staged, fw, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(back.get(), bw, rtol=1e-4, atol=1e-5)


def test_the_checkpoint_carries_the_blur(tmp_path):
    model = _model()
    path = save_checkpoint(tmp_path / "b.pt", model, CONFIG, input_blur_sigma_cells=2.0)
    assert FlowPipeline.from_checkpoint(path).input_blur_sigma_cells == 2.0
    plain = save_checkpoint(tmp_path / "p.pt", model, CONFIG)
    assert FlowPipeline.from_checkpoint(plain).input_blur_sigma_cells == 0.0
    assert (
        FlowPipeline.from_checkpoint(path, input_blur_sigma_cells=0.0).input_blur_sigma_cells == 0
    )


@pytest.mark.parametrize("bad", [-1.0, 100.0, "2", True])
def test_a_bad_blur_in_a_checkpoint_is_refused(tmp_path, bad):
    path = save_checkpoint(tmp_path / "x.pt", _model(), CONFIG, input_blur_sigma_cells=bad)
    with pytest.raises(CheckpointError, match="input_blur_sigma_cells"):
        FlowPipeline.from_checkpoint(path)
