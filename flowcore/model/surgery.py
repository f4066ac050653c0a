"""Weights of one FlowNetC carried into a smaller one: a narrower correlation window
(:func:`narrow_correlation`, exact, no retraining needed) or fewer channels
(:func:`narrow_width`, structured pruning: a student's start, which needs training).

FlowNetC's correlation (:mod:`flowcore.model.correlation`) gives one channel per
displacement d = (i_row, i_col) * stride - max_displacement, row-major, and the first
context layer, ``conv3_1``, reads ``cat(conv_redir, corr)``. A network with a smaller
``max_displacement`` at the same stride correlates a subset of the same displacements, in
the same order, so its ``conv3_1`` is the wider one's with the input channels of the
dropped displacements removed; every other weight is shared as it is.

Why: at 0.15 m cells conv3 is 1/8 of the grid (1.2 m per conv3 cell), and FlowNetC's
+-20 conv3 cells (+-24 m per frame) are 10x what a KITTI frame moves. The 416 channels
beyond +-4 cost 40 % of the network's head (docs/model.md, "A narrower correlation
window"); on twin 08 dropping them changed the refined rows by less than 0.1 IoU points.
"""

from __future__ import annotations

import dataclasses

import torch

from flowcore.model.config import ModelConfig

CONV3_1_WEIGHT = "context_encoder.layers.conv3_1.0.weight"


def _check_only_differs(wide: ModelConfig, narrow: ModelConfig, field: str, what: str) -> None:
    """ValueError naming every field other than ``field`` in which the configs differ."""
    others = {
        f.name: (getattr(wide, f.name), getattr(narrow, f.name))
        for f in dataclasses.fields(ModelConfig)
        if f.name != field and getattr(wide, f.name) != getattr(narrow, f.name)
    }
    if others:
        raise ValueError(f"only {field} may differ to narrow {what}, also differ: {others}")


def kept_displacement_channels(wide: ModelConfig, narrow: ModelConfig) -> list[int]:
    """Indices into ``wide``'s correlation channels of ``narrow``'s, in ``narrow``'s order.

    Raises ValueError unless the two configs differ only in ``max_displacement``, with
    ``narrow``'s at most ``wide``'s and both multiples of the shared ``corr_stride``.
    """
    _check_only_differs(wide, narrow, "max_displacement", "a correlation")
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


def _out_dim(key: str) -> int:
    """The output-channel axis of a weight: 1 for up-convolutions (in, out, k, k), else 0."""
    return 1 if ".deconv." in key or ".upflow." in key else 0


def narrow_width(
    state: dict[str, torch.Tensor], wide: ModelConfig, narrow: ModelConfig
) -> dict[str, torch.Tensor]:
    """``state`` of a ``wide`` network cut to the channels of a narrower ``narrow`` one
    (structured pruning): every convolution keeps its output channels of largest L1
    weight norm, in their order, and every layer reads the kept channels of what it
    reads (the concatenations of FlowNetC's context input and decoder included). The
    2 flow channels and the correlation's displacement channels are kept whole.

    A start for a narrower student (:mod:`flowcore.train.mimic`), not a network of its
    own: the correlation averages over the kept conv3 channels, so its values change, and
    the student needs training to work. Raises ValueError unless only ``width_mult``
    differs, ``narrow``'s being the smaller.
    """
    from flowcore.model.flownetc import build_model

    _check_only_differs(wide, narrow, "width_mult", "a network")
    if narrow.width_mult > wide.width_mult:
        raise ValueError(
            f"cannot widen a network ({wide.width_mult} -> {narrow.width_mult}): the new "
            f"channels have no weights"
        )
    model = build_model(narrow)
    target = model.state_dict()
    if set(target) != set(state):
        raise ValueError("state does not belong to a FlowNetC of this configuration")
    keep: dict[str, torch.Tensor] = {}  # layer weight key -> kept output channels

    def kept(key: str) -> torch.Tensor:
        if key not in keep:
            w = state[key]
            dim = _out_dim(key)
            n = target[key].shape[dim]
            norms = w.abs().sum(dim=[d for d in range(w.ndim) if d != dim])
            keep[key] = torch.sort(torch.topk(norms, n).indices).values
        return keep[key]

    def cat(*parts: tuple[torch.Tensor, int]) -> torch.Tensor:
        """Indices into a concatenation of pieces (kept indices, wide size)."""
        out, offset = [], 0
        for idx, size in parts:
            out.append(idx + offset)
            offset += size
        return torch.cat(out)

    def everything(n: int) -> tuple[torch.Tensor, int]:
        return torch.arange(n), n

    def piece(key: str) -> tuple[torch.Tensor, int]:
        return kept(key), state[key].shape[_out_dim(key)]

    feature = [f"feature_encoder.layers.{n}.0.weight" for n in model.feature_encoder.layers]
    context = [f"context_encoder.layers.{n}.0.weight" for n in model.context_encoder.layers]
    redir = "redir.0.weight"
    inputs: dict[str, torch.Tensor] = {feature[0]: torch.arange(wide.in_channels)}
    for prev, key in zip(feature, feature[1:], strict=False):
        inputs[key] = kept(prev)
    inputs[redir] = kept(feature[-1])
    inputs[context[0]] = cat(piece(redir), everything(wide.corr_channels))
    for prev, key in zip(context, context[1:], strict=False):
        inputs[key] = kept(prev)
    layer_key = {
        ("feature", n): f"feature_encoder.layers.{n}.0.weight" for n in model.feature_encoder.layers
    }
    layer_key.update(
        {
            ("context", n): f"context_encoder.layers.{n}.0.weight"
            for n in model.context_encoder.layers
        }
    )
    dec = model.decoder
    x = piece(context[-1])
    inputs[f"decoder.predict.predict_flow{dec.top_level}.weight"] = x[0]
    for level in dec.levels:
        deconv = f"decoder.deconv.deconv{level}.0.weight"
        inputs[deconv] = x[0]
        skip = layer_key[model.skip_taps[level]]
        x = (cat(piece(skip), piece(deconv), everything(2)), None)
        inputs[f"decoder.predict.predict_flow{level}.weight"] = x[0]
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        weight_key = key[: -len("bias")] + "weight" if key.endswith(".bias") else key
        v = value
        is_flow_layer = ".predict." in key or ".upflow." in key
        if not is_flow_layer:  # output channels (a bias has only those)
            dim = 0 if key.endswith(".bias") else _out_dim(key)
            v = v.index_select(dim, kept(weight_key))
        if key.endswith(".weight") and key in inputs:
            v = v.index_select(1 - _out_dim(key), inputs[key])
        if v.shape != target[key].shape:
            raise ValueError(
                f"{key}: cut to {tuple(v.shape)}, the narrow network has {tuple(target[key].shape)}"
            )
        out[key] = v.contiguous()
    return out
