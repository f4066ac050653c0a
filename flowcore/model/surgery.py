"""Weights of one FlowNetC carried into a narrower correlation window (no retraining).

FlowNetC's correlation (:mod:`flowcore.model.correlation`) gives one channel per
displacement d = (i_row, i_col) * stride - max_displacement, row-major, and the first
context layer, ``conv3_1``, reads ``cat(conv_redir, corr)``. A network with a smaller
``max_displacement`` at the same stride correlates a subset of the same displacements, in
the same order, so its ``conv3_1`` is the wider one's with the input channels of the
dropped displacements removed; every other weight is shared as it is.

Why: at 0.15 m cells conv3 is 1/8 of the grid (1.2 m per conv3 cell), and FlowNetC's
+-20 conv3 cells (+-24 m per frame) are 10x what a KITTI frame moves. The 416 channels
beyond +-4 cost 40 % of the network's head (docs/model.md, "A narrower correlation
window") and, measured on twin 08, carry no information the flow uses.
"""

from __future__ import annotations

import dataclasses

import torch

from flowcore.model.config import ModelConfig

CONV3_1_WEIGHT = "context_encoder.layers.conv3_1.0.weight"


def kept_displacement_channels(wide: ModelConfig, narrow: ModelConfig) -> list[int]:
    """Indices into ``wide``'s correlation channels of ``narrow``'s, in ``narrow``'s order.

    Raises ValueError unless the two configs differ only in ``max_displacement``, with
    ``narrow``'s at most ``wide``'s and both multiples of the shared ``corr_stride``.
    """
    others = {
        f.name: (getattr(wide, f.name), getattr(narrow, f.name))
        for f in dataclasses.fields(ModelConfig)
        if f.name != "max_displacement" and getattr(wide, f.name) != getattr(narrow, f.name)
    }
    if others:
        raise ValueError(
            f"only max_displacement may differ to narrow a correlation, also differ: {others}"
        )
    if narrow.max_displacement > wide.max_displacement:
        raise ValueError(
            f"cannot widen a correlation window ({wide.max_displacement} -> "
            f"{narrow.max_displacement}): the new displacements have no weights"
        )
    stride = wide.corr_stride
    n_wide = 2 * (wide.max_displacement // stride) + 1
    keep = [
        i
        for i in range(n_wide)
        if abs(i * stride - wide.max_displacement) <= narrow.max_displacement
    ]
    return [r * n_wide + c for r in keep for c in keep]


def narrow_correlation(
    state: dict[str, torch.Tensor], wide: ModelConfig, narrow: ModelConfig
) -> dict[str, torch.Tensor]:
    """``state`` of a ``wide`` network as the weights of a ``narrow`` one (a new dict).

    state: the wide network's ``state_dict``; its ``conv3_1`` weight is (C_out, R + n_w^2,
    3, 3) with R the redirection channels, and becomes (C_out, R + n_n^2, 3, 3). The
    narrow network's flow equals the wide one's wherever the wide one's dropped channels
    are zero; in general it differs, and how much is measured, not assumed.
    """
    idx = kept_displacement_channels(wide, narrow)
    if CONV3_1_WEIGHT not in state:
        raise ValueError(f"state has no {CONV3_1_WEIGHT}: not a FlowNetC state_dict")
    weight = state[CONV3_1_WEIGHT]
    redir = weight.shape[1] - wide.corr_channels
    if redir < 0:
        raise ValueError(
            f"{CONV3_1_WEIGHT} has {weight.shape[1]} input channels, fewer than the "
            f"{wide.corr_channels} correlation channels of the wide config"
        )
    out = dict(state)
    out[CONV3_1_WEIGHT] = torch.cat(
        [weight[:, :redir], weight[:, redir:][:, torch.tensor(idx)]], dim=1
    ).contiguous()
    return out


def widen_correlation(
    state: dict[str, torch.Tensor], narrow: ModelConfig, wide: ModelConfig
) -> dict[str, torch.Tensor]:
    """The inverse of :func:`narrow_correlation`: ``narrow``'s weights in a ``wide``
    network, with zero weights on the displacements it adds, so that the wide network
    gives the narrow one's flow (up to float summation order) at the wide one's cost.
    ``flowviz bench`` times the network shipped before the narrowing this way.
    """
    idx = kept_displacement_channels(wide, narrow)
    if CONV3_1_WEIGHT not in state:
        raise ValueError(f"state has no {CONV3_1_WEIGHT}: not a FlowNetC state_dict")
    weight = state[CONV3_1_WEIGHT]
    redir = weight.shape[1] - narrow.corr_channels
    corr = weight.new_zeros(weight.shape[0], wide.corr_channels, *weight.shape[2:])
    corr[:, torch.tensor(idx)] = weight[:, redir:]
    out = dict(state)
    out[CONV3_1_WEIGHT] = torch.cat([weight[:, :redir], corr], dim=1).contiguous()
    return out
