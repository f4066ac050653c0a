"""Proxy-flow regression: the warm start that stands in for pretrained weights.

Label-free "guided" learning (Zhu et al., "Guided Optical Flow Learning", 2017): before
its self-supervised objective, a network regresses a classical method's flow of the same
pair (OpenCV DIS on camera images, Farneback on grid maps), on the pixels or cells where
that flow is forward-backward consistent. No ground truth enters. Used by stage 0 of the
camera training (:mod:`flowcore.camera.train`) and by ``proxy`` in the grid training
(:mod:`flowcore.train.loop`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def proxy_epe(
    flows: list[torch.Tensor],
    target: torch.Tensor,
    weight: torch.Tensor,
    pyramid_weights,
    *,
    blocks: str = "all",
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Multi-scale end-point error to a proxy flow.

    Per level: the mean EPE, in that level's pixels, between the level's flow and the
    proxy down-sampled to it; levels weighted by ``pyramid_weights``. ``blocks`` says
    which of a level's pixels count:

    - "all" (dense image flow, the camera): the proxy area-down-sampled, over the level
      pixels whose input pixels are all weighted;
    - "weighted" (sparse grid maps, where few 4 x 4 blocks are fully occupied): the
      weighted mean of the proxy over the block's weighted cells, each level pixel
      weighted by the fraction of weighted cells in its block.

    Args:
        flows: FINEST FIRST, each (B, 2, h, w) in input pixels (FlowNetC's output).
        target: (B, 2, H, W) proxy flow in input pixels.
        weight: (B, 1, H, W) in [0, 1], 1 = use.
        pyramid_weights: per level, finest first; levels beyond weigh 0.

    Returns:
        (loss with gradient, per-level EPE in INPUT pixels, for logs).
    """
    H, W = target.shape[-2:]
    total = target.new_zeros(())
    epes = []
    for level, flow in enumerate(flows):
        w_level = pyramid_weights[level] if level < len(pyramid_weights) else 0.0
        h, w = flow.shape[-2:]
        stride = flow.new_tensor([W / w, H / h]).view(1, 2, 1, 1)
        if blocks == "all":
            t = F.adaptive_avg_pool2d(target, (h, w))
            m = (F.adaptive_avg_pool2d(weight, (h, w)) > 0.999).float()
        elif blocks == "weighted":
            m = F.adaptive_avg_pool2d(weight, (h, w))
            t = F.adaptive_avg_pool2d(target * weight, (h, w)) / m.clamp_min(1e-6)
        else:
            raise ValueError(f"blocks must be 'all' or 'weighted', got {blocks!r}")
        epe = ((flow - t) / stride).norm(dim=1, keepdim=True)
        val = (epe * m).sum() / m.sum().clamp_min(1e-6)
        epes.append(val * stride[0, 0, 0, 0])
        total = total + w_level * val
    return total, epes
