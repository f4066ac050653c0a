"""A student that copies a frozen network's flow (knowledge distillation, Hinton et al. 2015).

Not in the paper. Used to train a network narrower than the shipped one (issue 19: the
first image after a frame switch is bound by the network's multiply-accumulates) from the
shipped one's flows, with the label-free teacher's term and the paper's objective beside
it (:class:`flowcore.train.config.MimicConfig`).

Every level is compared with the same level of the frozen network, so the student gets a
dense target at each scale of its pyramid, not only at the finest one.
"""

from __future__ import annotations

import torch


def mimic_epe(
    student: list[torch.Tensor],
    network: list[torch.Tensor],
    pyramid_weights,
    input_hw: tuple[int, int],
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Multi-scale EPE of ``student``'s flows to ``network``'s.

    student, network: FINEST FIRST, level l as (B, 2, h_l, w_l) in INPUT cells (FlowNetC's
    outputs), the same shapes level by level; input_hw: the input grid's (H, W). Per
    level: the mean over every pixel of the flow difference's length in THAT LEVEL'S
    pixels (as :func:`flowcore.losses.proxy.proxy_epe`, so that the same
    ``pyramid_weights`` balance the levels), times ``pyramid_weights[l]`` (levels beyond
    weigh 0). Returns (loss with gradient through ``student`` only, per-level mean EPE in
    input cells, for logs).
    """
    if len(student) != len(network):
        raise ValueError(
            f"student has {len(student)} flow levels, the network it copies {len(network)}"
        )
    H, W = input_hw
    total = student[0].new_zeros(())
    epes = []
    for level, (s, t) in enumerate(zip(student, network, strict=True)):
        if s.shape != t.shape:
            raise ValueError(
                f"level {level}: student flow {tuple(s.shape)} vs network {tuple(t.shape)}"
            )
        h, w = s.shape[-2:]
        stride = s.new_tensor([W / w, H / h]).view(1, 2, 1, 1)
        diff_cells = s - t.detach()  # input cells
        epe = torch.linalg.vector_norm(diff_cells / stride, dim=1).mean()  # level pixels
        epes.append(torch.linalg.vector_norm(diff_cells.detach(), dim=1).mean())
        weight = pyramid_weights[level] if level < len(pyramid_weights) else 0.0
        total = total + weight * epe
    return total, epes
