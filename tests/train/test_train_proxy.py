"""The proxy warm start of grid training (``proxy`` in the config): Farneback's flow of the
augmented window as the first steps' target, then the paper's objective."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from toy_sequence import ToySequence

from flowcore.train.config import AugmentConfig, ProxyConfig, load_train_config
from flowcore.train.data import PairSource
from flowcore.train.loop import train

TINY = Path(__file__).with_name("tiny.yaml")


@pytest.fixture(scope="module")
def config():
    cfg = load_train_config(TINY)
    return dataclasses.replace(
        cfg,
        data=dataclasses.replace(cfg.data, crop_cells=96),
        proxy=ProxyConfig(method="farneback", steps=2),
    )


def _source(config):
    return PairSource(
        config.data,
        config.grid,
        augment=config.augment,
        sequences=[ToySequence(6)],
        proxy=config.proxy,
    )


def test_the_first_steps_regress_the_proxy_then_the_paper_takes_over(tmp_path, config):
    train(config, tmp_path, steps=3, progress=False, source=_source(config))
    log = [json.loads(x) for x in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert ["proxy" in r for r in log] == [True, True, False]
    assert log[0]["lr"] == config.proxy.lr and log[2]["lr"] == config.schedule.lr_at(2 / 3)
    assert log[0]["proxy_epe_cells"] > 0 and 0 < log[0]["proxy_weight_mean"] <= 1
    assert "data" in log[2] and "proxy" not in log[2]


def test_proxy_targets_follow_a_known_shift(config):
    """A relative shift of the second grid by (2, -3) cells on a static pair one frame
    apart: Farneback's consistent cells move by the pair's motion plus that shift."""
    cfg = dataclasses.replace(
        config,
        augment=AugmentConfig(
            enabled=True, rotation_deg=0.0, translation_m=0.0, relative_shift_cells=3
        ),
    )
    src = _source(cfg)
    from flowcore.train.augment import PairAugmentation

    still = PairAugmentation()
    shifted = PairAugmentation(relative_shift_rows=2, relative_shift_cols=-3)
    a = src.sample(0, still, crop_origin=(16, 16), with_proxy=True)
    b = src.sample(0, shifted, crop_origin=(16, 16), with_proxy=True)
    assert len(a) == 8 and a[4].shape == (2, 96, 96) and a[6].shape == (1, 96, 96)
    ok = (a[6][0] > 0) & (b[6][0] > 0)
    assert ok.mean() > 0.02  # the toy's walls and posts
    delta = np.median((b[4] - a[4])[:, ok], axis=1)  # (d_col, d_row) in cells
    assert abs(delta[0] + 3.0) < 0.5 and abs(delta[1] - 2.0) < 0.5
    # only occupied cells of their frame carry weight
    assert not (a[6][0] > 0)[a[2][0] == 0].any()


def test_proxy_config_is_checked():
    with pytest.raises(ValueError, match="needs a proxy.method"):
        ProxyConfig(steps=3)
    with pytest.raises(ValueError, match="farneback or dis"):
        ProxyConfig(method="raft", steps=3)
    assert not ProxyConfig().enabled and ProxyConfig(method="dis", steps=1).enabled


def test_weighted_blocks_use_only_the_weighted_cells():
    import torch

    from flowcore.losses.proxy import proxy_epe

    rng = np.random.default_rng(0)
    weight = torch.from_numpy((rng.random((1, 1, 32, 32)) < 0.1).astype(np.float32))
    target = torch.from_numpy(rng.normal(0, 50, (1, 2, 32, 32)).astype(np.float32))
    target = torch.where(weight > 0, torch.tensor([3.0, -1.0]).view(1, 2, 1, 1), target)
    flows = [
        torch.tensor([3.0, -1.0]).view(1, 2, 1, 1).expand(1, 2, 32 // s, 32 // s) for s in (4, 8)
    ]
    loss, epes = proxy_epe(flows, target, weight, (1.0, 1.0), blocks="weighted")
    assert float(loss) < 1e-5
    # "all" finds no fully weighted 4 x 4 block in 10 % sparse cells: nothing counts
    loss_all, _ = proxy_epe(flows, target, weight, (1.0, 1.0), blocks="all")
    assert float(loss_all) == 0.0
    off = [f + 1.0 for f in flows]
    _, epes = proxy_epe(off, target, weight, (1.0, 1.0), blocks="weighted")
    assert abs(float(epes[0]) - np.sqrt(2)) < 1e-4  # 1 cell off per axis, in input cells
