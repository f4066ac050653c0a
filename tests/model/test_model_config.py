"""ModelConfig: defaults, strict loading, validation."""

from __future__ import annotations

import pytest

from flowcore.model import ModelConfig


def test_defaults_are_flownetc_on_five_layers():
    cfg = ModelConfig()
    assert (cfg.in_channels, cfg.width_mult, cfg.reduced_field, cfg.half_res) == (
        5,
        1.0,
        False,
        False,
    )
    assert (cfg.max_displacement, cfg.corr_stride, cfg.leaky_slope) == (20, 2, 0.1)
    assert cfg.corr_channels == 441


def test_from_dict_round_trip_and_partial():
    cfg = ModelConfig.from_dict({"reduced_field": True, "half_res": True, "width_mult": 0.5})
    assert cfg == ModelConfig(width_mult=0.5, reduced_field=True, half_res=True)
    assert ModelConfig.from_dict(None) == ModelConfig()


def test_from_dict_rejects_unknown_keys_by_name():
    with pytest.raises(ValueError, match=r"\['reduce_field', 'widht'\]"):
        ModelConfig.from_dict({"reduce_field": True, "widht": 2, "in_channels": 5})


def test_frozen():
    with pytest.raises(AttributeError):
        ModelConfig().width_mult = 2.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"width_mult": 0.0},
        {"in_channels": 0},
        {"max_displacement": 5, "corr_stride": 2},
        {"corr_stride": 0},
        {"reduced_field": "yes"},
        {"leaky_slope": 1.5},
    ],
)
def test_invalid_values_raise(kwargs):
    with pytest.raises(ValueError):
        ModelConfig(**kwargs)
