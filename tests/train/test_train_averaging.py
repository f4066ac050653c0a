"""Weight averaging of snapshots (issue 16): the mean of the weights, checked by hand."""

import pytest
import torch

from flowcore.model import ModelConfig, build_model
from flowcore.train.averaging import average_checkpoints, average_states
from flowcore.train.checkpoint import CheckpointError, load_model, save_checkpoint

CFG = ModelConfig(width_mult=0.25, reduced_field=True)


def test_the_mean_of_two_states_is_halfway():
    a = {"w": torch.tensor([1.0, 3.0]), "n": torch.tensor(4)}
    b = {"w": torch.tensor([3.0, 5.0]), "n": torch.tensor(7)}
    out = average_states([a, b])
    assert torch.equal(out["w"], torch.tensor([2.0, 4.0])) and int(out["n"]) == 7


def test_states_that_differ_are_refused():
    with pytest.raises(ValueError, match="keys"):
        average_states([{"w": torch.zeros(2)}, {"v": torch.zeros(2)}])
    with pytest.raises(ValueError, match="shapes"):
        average_states([{"w": torch.zeros(2)}, {"w": torch.zeros(3)}])
    with pytest.raises(ValueError):
        average_states([])


def test_averaged_checkpoint_loads_and_holds_the_mean(tmp_path):
    torch.manual_seed(0)
    m1, m2 = build_model(CFG), build_model(CFG)
    with torch.no_grad():
        for p in m2.parameters():
            p.add_(1.0)
    p1 = save_checkpoint(tmp_path / "a.pt", m1, CFG, crop_cells=128)
    p2 = save_checkpoint(tmp_path / "b.pt", m2, CFG, crop_cells=160)
    out = average_checkpoints([p1, p2], tmp_path / "avg.pt")
    model, ckpt = load_model(out)
    for (name, w), w1, w2 in zip(
        model.state_dict().items(), m1.state_dict().values(), m2.state_dict().values(), strict=True
    ):
        if w.is_floating_point():
            assert torch.allclose(w, (w1 + w2) / 2, atol=1e-6), name
    assert ckpt.extra["crop_cells"] == 160  # the last checkpoint's settings
    assert [e["file"] for e in ckpt.extra["averaged_from"]] == ["a.pt", "b.pt"]


def test_checkpoints_of_different_networks_are_refused(tmp_path):
    other = ModelConfig(width_mult=0.5, reduced_field=True)
    p1 = save_checkpoint(tmp_path / "a.pt", build_model(CFG), CFG)
    p2 = save_checkpoint(tmp_path / "b.pt", build_model(other), other)
    with pytest.raises(CheckpointError, match="another network"):
        average_checkpoints([p1, p2], tmp_path / "avg.pt")
