"""Forward-backward occlusion (UnFlow): exact inverses are visible, inconsistencies are not."""

from __future__ import annotations

import torch

from flowcore.losses import border_mask, occlusion_mask


def _const(h, w, dc, dr):
    f = torch.zeros(1, 2, h, w, dtype=torch.float64)
    f[:, 0], f[:, 1] = dc, dr
    return f


def test_constant_flow_and_its_inverse_occlude_nothing():
    fw, bw = _const(12, 15, 2.0, 1.0), _const(12, 15, -2.0, -1.0)
    m = occlusion_mask(fw, bw)
    inside = border_mask(fw).bool()
    assert torch.all(m[inside] == 1.0)
    # targets off the grid read a zero backward flow: |f|^2 = 5 > 0.01 * 5 + 0.5
    assert torch.all(m[~inside] == 0.0)


def test_missing_backward_flow_is_occluded():
    fw, bw = _const(12, 15, 2.0, 0.0), _const(12, 15, -2.0, 0.0)
    bw[:, :, 4:8, 6:10] = 0.0  # frame-2 cells 6..9 claim no motion
    m = occlusion_mask(fw, bw)
    # frame-1 cell c lands on c + 2: cells 4..7 hit the bad region (row 4..7)
    assert torch.all(m[0, 0, 4:8, 4:8] == 0.0)
    assert torch.all(m[0, 0, :4, :13] == 1.0) and torch.all(m[0, 0, 8:, :13] == 1.0)


def test_threshold_pinned_by_hand():
    # bw = 0: occluded iff d^2 > 0.01 d^2 + 0.5, i.e. |d| > sqrt(0.5 / 0.99) = 0.7107
    zero = _const(5, 5, 0.0, 0.0)
    assert torch.all(occlusion_mask(_const(5, 5, 0.70, 0.0), zero)[..., :4] == 1.0)
    assert torch.all(occlusion_mask(_const(5, 5, 0.72, 0.0), zero)[..., :4] == 0.0)
    # alpha2 = 0 makes any inconsistency count
    assert torch.all(occlusion_mask(_const(5, 5, 0.1, 0.0), zero, alpha2=0.0)[..., :4] == 0.0)
