"""UnFlow's census data term (Meister et al. 2018, Sec. 3.3, "ternary census loss").

The census transform compares each pixel with its 7 x 7 neighbourhood (UnFlow's
``max_distance`` 3); UnFlow makes it soft and differentiable:

    t_k(x) = d_k / sqrt(0.81 + d_k^2),   d_k = I(x + o_k) - I(x),  I = grey value in 0..255

(49 values per pixel, the centre's 0), and compares two transforms by a soft Hamming
distance

    d_H(x) = sum_k (t1_k - t2_k)^2 / (0.1 + (t1_k - t2_k)^2)        (0 .. 49).

The data residual of the paper (Sec. III-A) is this distance between image 1 and image 2
warped back with the flow, and the robustifier is the paper's rho applied to its square,
rho(d_H^2) = (d_H^2 + 1e-3)^0.45 (UnFlow: a Charbonnier (d_H^2 + 1e-6)^0.45 on the same
distance). As in UnFlow, image 2 is warped first and then census-transformed, and pixels
within ``radius`` of the border (where the neighbourhood reads the zero padding) are no
valid data pixels. The census is invariant to additive and, up to the soft sign, to
multiplicative brightness changes, which is why UnFlow prefers it to a photometric
difference on KITTI.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from flowcore.losses.robust import eps, rho
from flowcore.losses.warp import backward_warp

CENSUS_RADIUS = 3  # 7 x 7, UnFlow's max_distance
_GREY = (0.2989, 0.5870, 0.1140)  # tf.image.rgb_to_grayscale, as UnFlow


def to_grey_255(image: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] (or (B, 1, H, W) grey) -> (B, 1, H, W) grey in 0..255."""
    if image.ndim != 4 or image.shape[1] not in (1, 3):
        raise ValueError(f"image must be (B, 3, H, W) or (B, 1, H, W), got {tuple(image.shape)}")
    if image.shape[1] == 1:
        return image * 255.0
    w = image.new_tensor(_GREY).view(1, 3, 1, 1)
    return (image * w).sum(1, keepdim=True) * 255.0


def census_transform(image: torch.Tensor, *, radius: int = CENSUS_RADIUS) -> torch.Tensor:
    """UnFlow's soft census: (B, C, H, W) image in [0, 1] -> (B, (2r+1)^2, H, W) in (-1, 1).

    Channel k is the normalised difference of the neighbour at offset k (row-major over
    the (2r+1)^2 window) to the centre, neighbours outside the image reading 0.
    """
    if radius < 1:
        raise ValueError(f"radius must be >= 1, got {radius}")
    grey = to_grey_255(image)
    size = 2 * radius + 1
    # identity kernels: one output channel per window offset (UnFlow's conv with eye)
    k = torch.eye(size * size, dtype=grey.dtype, device=grey.device).view(-1, 1, size, size)
    patches = F.conv2d(grey, k, padding=radius)
    d = patches - grey
    return d / torch.sqrt(0.81 + d.square())


def soft_hamming(t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
    """Soft Hamming distance of two census transforms (B, K, H, W) -> (B, 1, H, W)."""
    if t1.shape != t2.shape:
        raise ValueError(f"census transforms differ: {tuple(t1.shape)} and {tuple(t2.shape)}")
    d2 = (t1 - t2).square()
    return (d2 / (0.1 + d2)).sum(1, keepdim=True)


def census_interior(h: int, w: int, *, radius: int = CENSUS_RADIUS, like: torch.Tensor):
    """(1, 1, h, w) mask of the pixels whose census window lies inside the image."""
    m = like.new_zeros(1, 1, h, w)
    if h > 2 * radius and w > 2 * radius:
        m[..., radius:-radius, radius:-radius] = 1.0
    return m


def census_distance(
    image_1: torch.Tensor,
    image_2: torch.Tensor,
    flow_2_from_1: torch.Tensor,
    *,
    radius: int = CENSUS_RADIUS,
) -> torch.Tensor:
    """d_H between image 1 and image 2 warped back with the flow: (B, 1, H, W).

    Args:
        image_1, image_2: (B, 3, H, W) RGB in [0, 1].
        flow_2_from_1: (B, 2, H, W) pixels.
    """
    if image_1.shape != image_2.shape:
        raise ValueError(f"images differ: {tuple(image_1.shape)} and {tuple(image_2.shape)}")
    warped = backward_warp(image_2, flow_2_from_1)
    return soft_hamming(
        census_transform(image_1, radius=radius), census_transform(warped, radius=radius)
    )


def census_term(
    image_1: torch.Tensor,
    image_2: torch.Tensor,
    flow_2_from_1: torch.Tensor,
    m_data: torch.Tensor,
    *,
    radius: int = CENSUS_RADIUS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_data = m_data rho(d_H^2) + eps(m_data) per pixel (paper Eqs. 4-5 with the census).

    Returns:
        robust (B, 1, H, W) and regulariser (B, 1, H, W).
    """
    d = census_distance(image_1, image_2, flow_2_from_1, radius=radius)
    return m_data * rho(d.square()), eps(m_data)
