"""FlowNetC correlation layer in pure PyTorch (Dosovitskiy et al. 2015, Section 3, Eq. 1).

For every frame-1 position x and displacement d = (d_row, d_col) on a grid of step
``stride`` within ``max_displacement`` (kernel 1, as FlowNetC uses it):

    corr[b, k, y, x] = sum_c f1[b, c, y, x] * f2[b, c, y + d_row, x + d_col] / C

with f2 zero outside the map, C the channel count (FlowNet's normalisation by the kernel
volume, here 1 * 1 * C), and channel k = i_row * n + i_col for d = (i_row, i_col) * stride
- max_displacement, n = 2 * max_displacement / stride + 1 (row-major over (d_row, d_col),
as in FlowNet's Caffe/CUDA layer). FlowNetC: max_displacement 20, stride 2 -> 441 channels.

Several formulations are kept because they were measured against each other at the real
size (conv3 features (1, 256 w, 50, 50) of a 400 x 400 grid; figures in docs/model.md and
``flowviz bench model``); :func:`correlation` is the fastest, :func:`correlation_reference`
the plain loop the others are tested against.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import torch
import torch.nn.functional as F

Tensor = torch.Tensor
CorrelationFn = Callable[..., Tensor]


def _check(f1: Tensor, f2: Tensor, max_displacement: int, stride: int) -> int:
    """Validate inputs; returns n, the number of displacements per axis."""
    if f1.ndim != 4 or f1.shape != f2.shape:
        raise ValueError(
            f"correlation needs two (B, C, H, W) feature maps of one shape, got "
            f"{tuple(f1.shape)} and {tuple(f2.shape)}"
        )
    if stride < 1 or max_displacement < 0 or max_displacement % stride:
        raise ValueError(
            f"correlation needs stride >= 1 and max_displacement a multiple of it, got "
            f"max_displacement={max_displacement}, stride={stride}"
        )
    return 2 * (max_displacement // stride) + 1


def correlation_reference(
    f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2
) -> Tensor:
    """Plain FlowNet correlation, one shifted product per displacement (for tests and bench).

    f1, f2: (B, C, H, W) -> (B, n * n, H, W). A Python loop over the n * n displacements,
    vectorised over pixels and channels; nothing tuned.
    """
    n = _check(f1, f2, max_displacement, stride)
    _, c, h, w = f1.shape
    r = max_displacement
    f2p = F.pad(f2, (r, r, r, r))
    planes = []
    for i_row in range(n):
        for i_col in range(n):
            y0, x0 = i_row * stride, i_col * stride  # = d + r in the padded map
            planes.append((f1 * f2p[:, :, y0 : y0 + h, x0 : x0 + w]).sum(dim=1))
    return torch.stack(planes, dim=1) / c


def correlation_unfold(
    f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2, chunk: int = 16
) -> Tensor:
    """Correlation by ``F.unfold``: every f2 window gathered, multiplied by f1, summed.

    f1, f2: (B, C, H, W) -> (B, n * n, H, W). The gathered windows hold C * n^2 * H * W
    values (1.1 GB at the real size), so channels are processed ``chunk`` at a time.
    """
    n = _check(f1, f2, max_displacement, stride)
    b, c, h, w = f1.shape
    r = max_displacement
    f2p = F.pad(f2, (r, r, r, r))
    out = f1.new_zeros(b, n * n, h * w)
    for c0 in range(0, c, chunk):
        win = F.unfold(f2p[:, c0 : c0 + chunk], kernel_size=n, dilation=stride)
        win = win.view(b, -1, n * n, h * w)
        out = out + (win * f1[:, c0 : c0 + chunk].reshape(b, -1, 1, h * w)).sum(dim=1)
    return out.view(b, n * n, h, w) / c


def correlation_row_bmm(
    f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2
) -> Tensor:
    """Correlation by one batched matmul per row displacement.

    f1, f2: (B, C, H, W) -> (B, n * n, H, W). For displacement row i_row, every frame-1 row
    (W_p x C, columns of one parity p) is multiplied with the shifted frame-2 row of the same
    column parity (C x (W_p + 2 r / s)); the wanted products lie on a band of the result.
    """
    n = _check(f1, f2, max_displacement, stride)
    b, c, h, w = f1.shape
    r, k = max_displacement, max_displacement // stride
    f2p = F.pad(f2, (r, r, r, r))
    out = f1.new_empty(b, n, n, h, w)
    for p in range(stride):
        a = f1[:, :, :, p::stride].permute(0, 2, 3, 1).reshape(b * h, -1, c)
        wp = a.shape[1]
        rows = f2p[:, :, :, p::stride][..., : wp + 2 * k].permute(0, 2, 1, 3).contiguous()
        for i_row in range(n):
            y0 = i_row * stride
            prod = torch.bmm(a, rows[:, y0 : y0 + h].reshape(b * h, c, wp + 2 * k))
            band = prod.as_strided((b * h, wp, n), (prod.stride(0), prod.stride(1) + 1, 1))
            out[:, i_row, :, :, p::stride] = band.view(b, h, wp, n).permute(0, 3, 1, 2)
    return out.view(b, n * n, h, w) / c


def correlation_local_bmm(
    f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2
) -> Tensor:
    """Correlation as matmuls over local windows, after splitting both maps by parity.

    f1, f2: (B, C, H, W) -> (B, n * n, H, W), channels-last in memory (the layout the next
    convolution prefers). Positions (y, x) = (s i + p_row, s j + p_col) only meet frame-2
    positions of the same residues, so each of the s^2 residue classes is a stride-1
    correlation of radius k = r / s. There, the window of frame-2 rows i .. i + 2k (all
    W_j + 2k columns, ((2k+1)(W_j+2k)) x C) meets frame-1 row i (W_j x C) in one matmul per
    row, batched over rows; the wanted products are a band of width n. The windows are
    overlapping views (``unfold``), so the only copy is one channels-last, zero-padded map
    per residue class. At the real size this is 47 % useful work in 4 large GEMMs, which
    beats exact-work formulations whose products are too small for the BLAS kernels. The
    window is the left operand because with it on the right, oneDNN's bf16 matmul (under
    autocast) first copies the overlapping windows out (2.5x slower; docs/model.md).
    """
    n = _check(f1, f2, max_displacement, stride)
    b, c, h, w = f1.shape
    k = max_displacement // stride
    f1_cl = (f1 * (1.0 / c)).permute(0, 2, 3, 1)  # FlowNet's 1/C, on the smaller operand
    f2_cl = f2.permute(0, 2, 3, 1)
    out = f1.new_empty(b, h, w, n, n)
    for p_row in range(stride):
        for p_col in range(stride):
            a = f1_cl[:, p_row::stride, p_col::stride]  # (B, Hi, Wj, C)
            hi, wj = a.shape[1], a.shape[2]
            if hi == 0 or wj == 0:
                continue
            # Residue (p_row, p_col) of the max_displacement-padded f2, as in FlowNet: since
            # r = k s, padded index s (i + k) + p holds f2[s i + p].
            q = F.pad(f2_cl[:, p_row::stride, p_col::stride], (0, 0, k, k, k, k))
            wq = wj + 2 * k
            for bi in range(b):
                # win[i] = rows i .. i + 2k of q, flattened to ((2k+1) * wq, C): a view.
                win = q[bi].reshape(hi + 2 * k, wq * c).unfold(0, n, 1).transpose(1, 2)
                win = win.reshape(hi, n * wq, c)
                prod = torch.matmul(win, a[bi].transpose(1, 2))  # (Hi, n * wq, Wj)
                # prod[i, i_row * wq + j + i_col, j] is displacement (i_row, i_col) at (i, j).
                s0, s1 = prod.stride(0), prod.stride(1)
                band = prod.as_strided((hi, wj, n, n), (s0, s1 + 1, wq * s1, s1))
                out[bi, p_row::stride, p_col::stride] = band
    return out.view(b, h, w, n * n).permute(0, 3, 1, 2)


@lru_cache(maxsize=32)
def _band_index(hi: int, wj: int, k: int) -> Tensor:
    """Flat indices into the (hi wj) x ((hi + 2k)(wj + 2k)) product of
    :func:`correlation_window_gather`: for frame-1 cell (i, j) and displacement (i_row,
    i_col), the frame-2 cell (i + i_row, j + i_col) of the k-padded map; (hi wj n n,)."""
    n, hq, wq = 2 * k + 1, hi + 2 * k, wj + 2 * k
    i = torch.arange(hi).view(hi, 1, 1, 1)
    j = torch.arange(wj).view(1, wj, 1, 1)
    i_row = torch.arange(n).view(1, 1, n, 1)
    i_col = torch.arange(n).view(1, 1, 1, n)
    return ((i * wj + j) * (hq * wq) + (i + i_row) * wq + j + i_col).reshape(-1)


def correlation_window_gather(
    f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2
) -> Tensor:
    """Correlation as one batched matmul of all cells against all cells per residue class,
    and one gather of the wanted products.

    f1, f2: (B, C, H, W) -> (B, n * n, H, W). As in :func:`correlation_local_bmm` the maps
    split by parity into s^2 stride-1 problems of radius k = r / s; here each is a single
    (Hi Wj x C) @ (C x (Hi + 2k)(Wj + 2k)) product of every frame-1 cell with every cell of
    the k-padded frame-2 map, batched over B and the residue classes, and the n^2 wanted
    products per cell come out by one gather with constant indices. Only reshapes,
    permutes, one matmul and one gather: the graph exports as it is to ONNX / OpenVINO
    (the local-window form needs ``as_strided``), and at tile size (20 x 20 features: 2x
    the useful work) it is one large GEMM instead of one small one per batch item; on a
    whole 400-cell grid (52 x 52) it computes ~5x the useful products.
    """
    n = _check(f1, f2, max_displacement, stride)
    b, c, h, w = f1.shape
    s, r, k = stride, max_displacement, max_displacement // stride
    ph, pw = (-h) % s, (-w) % s  # to whole residue classes; cropped at the end
    if ph or pw:
        f1, f2 = F.pad(f1, (0, pw, 0, ph)), F.pad(f2, (0, pw, 0, ph))
    hi, wj = (h + ph) // s, (w + pw) // s
    hq, wq = hi + 2 * k, wj + 2 * k
    # (B s s, Hi Wj, C): residue (p_row, p_col) of frame 1, FlowNet's 1/C on the smaller side
    a = (f1 * (1.0 / c)).reshape(b, c, hi, s, wj, s).permute(0, 3, 5, 2, 4, 1)
    a = a.reshape(b * s * s, hi * wj, c)
    # (B s s, C, Hq Wq): padded by r = k s, index s (i + k) + p of the padded map holds f2[s i + p]
    q = F.pad(f2, (r, r, r, r)).reshape(b, c, hq, s, wq, s).permute(0, 3, 5, 1, 2, 4)
    q = q.reshape(b * s * s, c, hq * wq)
    prod = torch.bmm(a, q).reshape(b * s * s, hi * wj * hq * wq)
    out = prod[:, _band_index(hi, wj, k).to(prod.device)]  # (B s s, Hi Wj n n)
    out = out.reshape(b, s, s, hi, wj, n * n).permute(0, 5, 3, 1, 4, 2)
    out = out.reshape(b, n * n, h + ph, w + pw)
    return out[:, :, :h, :w] if ph or pw else out


def correlation(f1: Tensor, f2: Tensor, *, max_displacement: int = 20, stride: int = 2) -> Tensor:
    """FlowNetC correlation, the fastest formulation measured on CPU (see module docstring).

    f1, f2: (B, C, H, W) features of frames 1 and 2 -> (B, n * n, H, W) with
    n = 2 * max_displacement / stride + 1; channel order and normalisation as in
    :func:`correlation_reference`. Differentiable in both inputs.
    """
    return correlation_local_bmm(f1, f2, max_displacement=max_displacement, stride=stride)


# The formulations that ``flowviz bench model`` times against each other.
CORRELATION_METHODS: dict[str, CorrelationFn] = {
    "reference_shifted_products": correlation_reference,
    "unfold_chunked": correlation_unfold,
    "row_band_bmm": correlation_row_bmm,
    "local_window_bmm": correlation_local_bmm,
    "window_gather": correlation_window_gather,
}
