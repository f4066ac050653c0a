"""LossConfig: strict loading, validation, round trip."""

from __future__ import annotations

import pytest

from flowcore.losses import UNFLOW_PYRAMID_WEIGHTS, LossConfig


def test_defaults_follow_the_paper_and_unflow():
    cfg = LossConfig()
    assert cfg.pyramid_weights == (12.7, 4.35, 3.9, 3.4, 1.1) == UNFLOW_PYRAMID_WEIGHTS
    assert (cfg.occ_alpha1, cfg.occ_alpha2) == (0.01, 0.5)
    # The weights are measured, not the paper's (see LossConfig): data leads.
    assert (cfg.w_data, cfg.w_motion, cfg.w_spatial, cfg.w_mask_reg) == (1.0, 0.003, 0.003, 1.0)
    assert cfg.border == "empty" and not cfg.use_occlusion
    assert cfg.residual_unit == "cells" and cfg.stop_gradient_through_fit


def test_from_dict_round_trip_and_lists_become_tuples():
    cfg = LossConfig.from_dict(
        {"w_motion": 0.5, "pyramid_weights": [1.0, 2.0], "use_motion": False}
    )
    assert cfg.pyramid_weights == (1.0, 2.0) and cfg.w_motion == 0.5 and not cfg.use_motion
    assert LossConfig.from_dict(cfg.to_dict()) == cfg
    assert LossConfig.from_dict({}) == LossConfig()


def test_bad_border_is_rejected():
    with pytest.raises(ValueError, match="border"):
        LossConfig(border="wrap")


def test_unknown_keys_are_rejected():
    with pytest.raises(ValueError, match="w_moton"):
        LossConfig.from_dict({"w_moton": 1.0})


@pytest.mark.parametrize(
    "bad",
    [
        {"w_data": -1.0},
        {"w_spatial": float("nan")},
        {"w_motion": True},
        {"pyramid_weights": []},
        {"pyramid_weights": [1.0, -2.0]},
        {"residual_unit": "feet"},
        {"fit_weights": "everything"},
        {"fit_reweight_iters": -1},
        {"fit_reweight_iters": 1.5},
        {"use_motion": "yes"},
    ],
)
def test_invalid_values_are_rejected(bad):
    with pytest.raises(ValueError, match="LossConfig"):
        LossConfig.from_dict(bad)
