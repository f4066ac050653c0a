"""Pieces of ``flowviz bench model`` that can be checked without timing the network."""

from __future__ import annotations

import pytest
import torch

from flowcore.bench import model as bench
from flowcore.model import ModelConfig


def test_table_configs_without_files_use_table_i_switches(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "CONFIG_DIR", tmp_path)
    configs, source = bench._table_configs()
    assert configs["id1"] == configs["id2"] == configs["id3"] == ModelConfig()
    assert configs["id4"] == ModelConfig(reduced_field=True)
    assert configs["id5"] == ModelConfig(reduced_field=True, half_res=True)
    assert all("no shipped config file" in s for s in source.values())


def test_table_configs_read_the_model_section(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "CONFIG_DIR", tmp_path)
    (tmp_path / "id4.yaml").write_text("name: id4\nmodel:\n  width_mult: 0.5\n")
    configs, source = bench._table_configs()
    assert configs["id4"] == ModelConfig(width_mult=0.5, reduced_field=True)
    assert source["id4"] == str(tmp_path / "id4.yaml")
    (tmp_path / "id5.yaml").write_text("model:\n  widht: 0.5\n")
    with pytest.raises(ValueError, match=r"id5.yaml.*widht"):
        bench._table_configs()


def test_interleaved_timing_counts_each_variant():
    calls = {"a": 0, "b": 0}

    def make(name):
        def fn():
            calls[name] += 1

        return fn

    out = bench._interleaved_ms({"a": (make("a"), 3), "b": (make("b"), 1)})
    assert calls == {"a": 4, "b": 2}  # one warm-up each
    assert set(out) == {"a", "b"} and out["a"]["min"] <= out["a"]["median"]


def test_fallback_warp_loss_vanishes_for_the_true_shift():
    # grid_2 holds grid_1's content one column to the right: flow_2_from_1 d_col = +1.
    # Empty border columns, so that nothing leaves the grid.
    g1 = torch.rand(1, 2, 12, 16)
    g1[..., :2] = g1[..., -2:] = 0
    g2 = torch.roll(g1, shifts=1, dims=-1)
    fw = torch.zeros(1, 2, 3, 4)  # coarse level: up-sampled, values already in cells
    fw[:, 0] = 1.0
    assert bench._warp_l1(g1, g2, [fw], [-fw]) < 1e-5
    assert bench._warp_l1(g1, g2, [fw * 0], [fw * 0]) > 0.1


def test_runtime_table_times_the_staged_first_image_beside_the_reference():
    """The forward-first variants (issue 19) run in the same table as the reference, and
    their forward flow is the reference's."""
    from flowcore.bench.runtimes import _time_workload
    from flowcore.model import build_model

    cfg = ModelConfig(width_mult=0.25, reduced_field=True)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():  # the untrained head predicts zero flow: give it some
        for name, w in model.decoder.named_parameters():
            if "predict" in name:
                w.normal_(0.0, 0.05)
    a, b = torch.rand(2, 5, 64, 64), torch.rand(2, 5, 64, 64)
    out = _time_workload(model, cfg, a, b, 1, [], None, None, compile=False)
    rows = out["rows"]
    for k in ("pytorch_fp32_forward_first", "pytorch_fp32_forward_step"):
        assert rows[k]["median_ms"] > 0 and rows[k]["ratio_reference_over_this_median"] > 0
        assert rows[k]["flow_max_abs_diff_cells"] < 1e-4


def test_a_narrowed_network_is_timed_against_the_previous_wide_architecture():
    """With a +-4 correlation window the reference is the +-20 architecture carrying the
    same weights (zeros on the added displacements): the same flow at the old cost."""
    from flowcore.bench.runtimes import PREVIOUS_MAX_DISPLACEMENT, _time_workload, previous_network
    from flowcore.model import build_model

    cfg = ModelConfig(width_mult=0.125, reduced_field=True, max_displacement=4)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():
        for name, w in model.decoder.named_parameters():
            if "predict" in name:
                w.normal_(0.0, 0.05)
    wide = previous_network(model, cfg)
    assert wide.context_encoder.layers["conv3_1"][0].in_channels == 4 + 441
    assert PREVIOUS_MAX_DISPLACEMENT == 20
    a, b = torch.rand(2, 5, 64, 64), torch.rand(2, 5, 64, 64)
    rows = _time_workload(model, cfg, a, b, 1, [], None, None, compile=False)["rows"]
    assert rows["pytorch_fp32"]["flow_max_abs_diff_cells"] < 1e-4
    assert rows["pytorch_fp32"]["flow_max_abs_diff_cells"] >= 0
    with torch.no_grad():
        assert model(a, b)[0].abs().max() > 0.01  # a flow to agree on
    # a stride that 20 is not a multiple of: timed as it is, and the JSON says so
    from flowcore.bench.runtimes import previous_max_displacement

    odd = ModelConfig(width_mult=0.125, reduced_field=True, max_displacement=6, corr_stride=3)
    assert previous_max_displacement(odd) == 6
    odd_model = build_model(odd)
    assert previous_network(odd_model, odd) is odd_model
    assert previous_max_displacement(cfg) == 20


def test_the_shipped_student_is_timed_against_the_width05_network_it_replaced():
    """Serving the shipped width-0.25 checkpoint, the reference is width05 (width 0.5,
    shipped until 2026-12-24) at +-20: another network, so flow differences are taken to
    the served network's own flow, and the reference row's is the networks' difference."""
    from flowcore.bench.runtimes import _time_workload, reference_network
    from flowcore.pipeline import FlowPipeline

    served = FlowPipeline.from_checkpoint(None)
    model, cfg = served.model, served.model_config
    ref = reference_network(model, cfg, serves_default=True)
    assert not ref.same_weights and "width05" in ref.name
    assert (ref.config.width_mult, ref.config.max_displacement) == (0.5, 20)
    assert ref.network.context_encoder.layers["conv3_1"][0].in_channels > 441
    # not serving the default (a finetuned copy, an explicit file): its own weights at +-20
    own = reference_network(model, cfg, serves_default=False)
    assert own.same_weights and own.config.width_mult == cfg.width_mult
    torch.manual_seed(0)
    a, b = torch.rand(1, 5, 64, 64), torch.rand(1, 5, 64, 64)
    out = _time_workload(model, cfg, a, b, 1, [], None, None, compile=False, reference=ref)
    assert out["flow_differences_to"].startswith("pytorch_fp32")
    rows = out["rows"]
    assert rows["pytorch_fp32"]["flow_max_abs_diff_cells"] == 0
    assert rows["pytorch_fp32_forward_first"]["flow_max_abs_diff_cells"] < 1e-4
    assert rows["eager_fp32_reference"]["flow_max_abs_diff_cells"] > 1e-3  # another network


def test_tile_choice_times_the_checkpoints_tiles_beside_the_previous_ones():
    """A checkpoint shipped with another tile is timed against the previous 160-cell tiles
    in the same run: 2 x 2 tiles of 208 on a 400-cell grid against 3 x 3 of 160."""
    from flowcore.bench.runtimes import PREVIOUS_TILE_CELLS, _tile_choice
    from flowcore.model import build_model

    cfg = ModelConfig(width_mult=0.25, reduced_field=True)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    x1, x2 = torch.rand(1, 5, 400, 400), torch.rand(1, 5, 400, 400)
    out = _tile_choice(model, x1, x2, 208, 16, 1)
    assert out["previous_tile_cells"] == PREVIOUS_TILE_CELLS == 160
    assert out["tiles"] == {"checkpoint": 4, "previous": 9}
    assert out["cells"] == {"checkpoint": 4 * 208 * 208, "previous": 9 * 160 * 160}
    rows = out["rows"]
    assert rows["previous_tiles_eager_fp32_reference"]["ratio_reference_over_this_median"] == 1.0
    for k in ("tiles_forward_first_jump", "tiles_forward_first_step"):
        assert rows[k]["median_ms"] > 0
