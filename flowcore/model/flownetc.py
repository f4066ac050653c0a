"""FlowNetC on grid maps (Dosovitskiy et al. 2015, Section 3; paper Section V-B).

Layout (channels at width_mult 1; "k/s" = kernel/stride; LeakyReLU 0.1 after every conv):

    shared encoder   conv1 7/2 64 -> conv2 5/2 128 -> conv3 5/2 256     (both grids, one batch)
    correlation      conv3 of grid 1 vs grid 2, max displacement 20, stride 2 -> 441
    redirection      conv_redir 1/1 32 on conv3 of grid 1
    context          cat(redir, corr) -> conv3_1 3/1 256 -> conv4 3/2 512 -> conv4_1 512
                     -> conv5 3/2 512 -> conv5_1 512 [-> conv6 3/2 1024 -> conv6_1 1024]
    decoder          from the deepest feature: predict_flow (3/1 -> 2), then per finer level
                     cat(skip, deconv 4/2 of the features, 4/2 up-convolved flow) -> predict_flow

Skips are conv5_1, conv4_1, conv3_1, conv2 of grid 1 (and conv1 with ``half_res``), as in
FlowNetC. ``reduced_field`` (R) drops conv6/conv6_1, ``half_res`` (H) adds the conv1 level.

Units. Each ``predict_flow`` head regresses flow in cells of its own level (a level-l cell
is 2^l input cells); :meth:`FlowNetC.forward` multiplies by the level's stride, so every
returned flow is in CELLS OF THE INPUT GRID and reaching full resolution needs only
interpolation (:func:`upsample_flow`), never rescaling. Channel 0 = d_col, 1 = d_row.

Sizes. Inputs of any H x W are zero-padded at the bottom and right to a multiple of the
total stride (64, or 32 with R) and level outputs are cropped back to ceil(H / s) x
ceil(W / s), so a 400 x 400 grid gives 100 x 100 at 1/4. Output cell (i, j) at stride s
covers input cells [s i, s i + s) x [s j, s j + s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial

import torch
import torch.nn.functional as F
from torch import nn

from flowcore.model.config import ModelConfig
from flowcore.model.correlation import CorrelationFn, correlation

Tensor = torch.Tensor

# (name, out channels at width 1, kernel, stride): FlowNetC's encoder (Dosovitskiy et al. Sec. 3).
FEATURE_LAYERS: tuple[tuple[str, int, int, int], ...] = (
    ("conv1", 64, 7, 2),
    ("conv2", 128, 5, 2),
    ("conv3", 256, 5, 2),
)
REDIR_CHANNELS = 32
CONTEXT_LAYERS: tuple[tuple[str, int, int, int], ...] = (
    ("conv3_1", 256, 3, 1),
    ("conv4", 512, 3, 2),
    ("conv4_1", 512, 3, 1),
    ("conv5", 512, 3, 2),
    ("conv5_1", 512, 3, 1),
    ("conv6", 1024, 3, 2),
    ("conv6_1", 1024, 3, 1),
)
# Output channels of the feature up-convolution that produces level l (stride 2^l), FlowNet.
DECONV_CHANNELS: dict[int, int] = {5: 512, 4: 256, 3: 128, 2: 64, 1: 32}


def scaled_channels(channels: int, width_mult: float) -> int:
    """A convolution's width under ``width_mult`` (rounded, at least 1)."""
    return max(1, round(channels * width_mult))


def _conv(in_ch: int, out_ch: int, kernel: int, stride: int, slope: float) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride, padding=(kernel - 1) // 2),
        nn.LeakyReLU(slope, inplace=True),
    )


def _deconv(in_ch: int, out_ch: int, slope: float) -> nn.Sequential:
    # 4x4 stride-2 padding-1 up-convolution: exactly doubles H and W (FlowNet's "upconv").
    return nn.Sequential(
        nn.ConvTranspose2d(in_ch, out_ch, 4, 2, 1), nn.LeakyReLU(slope, inplace=True)
    )


class ConvStack(nn.Module):
    """Plain conv + LeakyReLU layers in order; returns every layer's output by name.

    layers: (name, out channels, kernel, stride), channels already scaled.
    forward: (B, in_channels, H, W) -> {name: (B, C_l, H / S_l, W / S_l)}.
    """

    def __init__(
        self, in_channels: int, layers: Sequence[tuple[str, int, int, int]], *, slope: float
    ):
        super().__init__()
        self.layers = nn.ModuleDict()
        ch = in_channels
        for name, out_ch, kernel, stride in layers:
            self.layers[name] = _conv(ch, out_ch, kernel, stride, slope)
            ch = out_ch
        self.out_channels = ch

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        taps = {}
        for name, layer in self.layers.items():
            x = layer(x)
            taps[name] = x
        return taps


class FlowDecoder(nn.Module):
    """FlowNet's refinement: up-convolutions with a flow prediction at every level.

    top_level: level of the deepest feature (6, or 5 with R); skip_channels: {level:
    channels} of the skip features for every finer level down to the finest one.
    forward(top (B, C, H/2^top, W/2^top), skips {level: (B, C_l, H/2^l, W/2^l)}) ->
    [(level, flow (B, 2, H/2^l, W/2^l) in level-l cells)], finest first.
    """

    def __init__(
        self,
        top_level: int,
        top_channels: int,
        skip_channels: dict[int, int],
        deconv_channels: dict[int, int],
        *,
        slope: float,
    ):
        super().__init__()
        self.levels = sorted(skip_channels, reverse=True)  # coarse to fine, below top_level
        if self.levels != list(range(top_level - 1, top_level - 1 - len(self.levels), -1)):
            raise ValueError(
                f"skip levels must be consecutive below {top_level}, got {sorted(skip_channels)}"
            )
        self.top_level = top_level
        self.predict = nn.ModuleDict(
            {f"predict_flow{top_level}": nn.Conv2d(top_channels, 2, 3, 1, 1)}
        )
        self.deconv = nn.ModuleDict()
        self.upflow = nn.ModuleDict()
        ch = top_channels
        for level in self.levels:
            self.deconv[f"deconv{level}"] = _deconv(ch, deconv_channels[level], slope)
            self.upflow[f"upsampled_flow{level + 1}_to_{level}"] = nn.ConvTranspose2d(
                2, 2, 4, 2, 1, bias=False
            )
            ch = skip_channels[level] + deconv_channels[level] + 2
            self.predict[f"predict_flow{level}"] = nn.Conv2d(ch, 2, 3, 1, 1)

    def forward(self, top: Tensor, skips: dict[int, Tensor]) -> list[tuple[int, Tensor]]:
        x = top
        flow = self.predict[f"predict_flow{self.top_level}"](x)
        out = [(self.top_level, flow)]
        for level in self.levels:
            up_feat = self.deconv[f"deconv{level}"](x)
            up_flow = self.upflow[f"upsampled_flow{level + 1}_to_{level}"](flow)
            x = torch.cat([skips[level], up_feat, up_flow], dim=1)
            flow = self.predict[f"predict_flow{level}"](x)
            out.append((level, flow))
        return out[::-1]


class FlowNetC(nn.Module):
    """FlowNetC for two multi-layer grid maps; see the module docstring for layout and units.

    Sub-blocks come in as arguments (``build_model`` assembles them from a ModelConfig):
    feature_encoder (shared, conv1..conv3), redir (conv_redir), context_encoder (conv3_1 ..
    deepest), decoder, and ``correlation_fn(f1, f2) -> (B, n^2, h, w)``.

    ``channels_last`` stores the weights NHWC and runs every layer on NHWC activations:
    oneDNN's direct convolutions are fastest in that layout on CPU, and with NCHW weights
    each forward would re-order them (~10 ms of a 400 x 400 id4 pass; docs/model.md).
    It changes memory layout only, never values or the (B, C, H, W) shapes.
    """

    def __init__(
        self,
        *,
        feature_encoder: ConvStack,
        redir: nn.Module,
        context_encoder: ConvStack,
        decoder: FlowDecoder,
        correlation_fn: CorrelationFn,
        in_channels: int,
        skip_taps: dict[int, tuple[str, str]],
        leaky_slope: float = 0.1,
        channels_last: bool = True,
    ):
        super().__init__()
        self.feature_encoder = feature_encoder
        self.redir = redir
        self.context_encoder = context_encoder
        self.decoder = decoder
        self.correlation_fn = correlation_fn
        self.in_channels = in_channels
        # level -> ("feature" | "context", layer name) of the skip feature (grid 1's for "feature").
        self.skip_taps = dict(skip_taps)
        self.leaky_slope = leaky_slope
        self.channels_last = channels_last
        self.total_stride = 2**decoder.top_level
        if channels_last:
            self.to(memory_format=torch.channels_last)

    def _check_inputs(self, grid_1: Tensor, grid_2: Tensor) -> None:
        for name, g in (("grid_1", grid_1), ("grid_2", grid_2)):
            if g.ndim != 4:
                raise ValueError(f"{name} must be (B, C, H, W), got shape {tuple(g.shape)}")
            if g.shape[1] != self.in_channels:
                raise ValueError(
                    f"{name} has {g.shape[1]} channels, the model expects {self.in_channels}; "
                    f"shape {tuple(g.shape)}"
                )
        if grid_1.shape[0] != grid_2.shape[0]:
            raise ValueError(
                f"batch sizes differ: grid_1 {tuple(grid_1.shape)}, grid_2 {tuple(grid_2.shape)}"
            )
        if grid_1.shape[2:] != grid_2.shape[2:]:
            raise ValueError(
                f"grid sizes differ: grid_1 {tuple(grid_1.shape)}, grid_2 {tuple(grid_2.shape)}"
            )

    def forward(self, grid_1: Tensor, grid_2: Tensor) -> list[Tensor]:
        """grid_1, grid_2: (B, C, H, W) -> flows [(B, 2, ceil(H/s), ceil(W/s))], finest first.

        s runs over the output strides (4, 8, ..., 64; from 2 with half_res; to 32 with
        reduced_field); values are flow_2_from_1 in input-grid cells, channel 0 = d_col.
        """
        self._check_inputs(grid_1, grid_2)
        b = grid_1.shape[0]
        feats = self._encode(torch.cat([grid_1, grid_2], dim=0))
        f1, f2 = feats["conv3"][:b], feats["conv3"][b:]
        return self._head(feats, f1, f2, slice(0, b), grid_1)

    def forward_pair(self, grid_1: Tensor, grid_2: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """Both directions at once: (flows of grid_2 <- grid_1, flows of grid_1 <- grid_2),
        each as :meth:`forward` returns them.

        The same numbers as ``forward(cat(g1, g2), cat(g2, g1))`` split in halves, but the
        shared encoder (half of a pass) sees each grid once instead of twice: the correlation
        and everything after it run on the batch of both directions.
        """
        self._check_inputs(grid_1, grid_2)
        b = grid_1.shape[0]
        feats = self._encode(torch.cat([grid_1, grid_2], dim=0))
        c3 = feats["conv3"]
        f_a = c3  # (2B, ...): grid 1 then grid 2 = the "first" frame of each direction
        f_b = torch.cat([c3[b:], c3[:b]], dim=0)
        flows = self._head(feats, f_a, f_b, slice(None), grid_1)
        return [f[:b] for f in flows], [f[b:] for f in flows]

    def encode(self, grid: Tensor) -> dict[str, Tensor]:
        """(N, C, H, W) grids -> the features of them that :meth:`flows_from_features`
        needs (conv3 and the encoder's skip taps), each (N, C', h', w').

        Encoding each grid once and pairing the features is what :meth:`forward_pair` does
        inside one call; this split lets a caller keep a grid's features for the next pair
        (:mod:`flowcore.model.staged`)."""
        feats = self._encode(grid)
        keep = {"conv3"} | {n for kind, n in self.skip_taps.values() if kind == "feature"}
        return {k: v for k, v in feats.items() if k in keep}

    def flows_from_features(
        self, feats_1: dict[str, Tensor], feats_2: dict[str, Tensor], like: Tensor
    ) -> list[Tensor]:
        """Flows of grid_2 <- grid_1 from both grids' :meth:`encode` features, as
        :meth:`forward` returns them (cropped to ``like``'s (H, W), in its dtype)."""
        return self._head(feats_1, feats_1["conv3"], feats_2["conv3"], slice(None), like)

    def _encode(self, x: Tensor) -> dict[str, Tensor]:
        """(N, C, H, W) grids -> the shared encoder's features, padded to the total stride."""
        s = self.total_stride
        pad_h, pad_w = (-x.shape[2]) % s, (-x.shape[3]) % s
        if pad_h or pad_w:  # zero padding = empty cells
            x = F.pad(x, (0, pad_w, 0, pad_h))
        if self.channels_last:
            # With the NHWC weights, an NHWC input keeps every layer on oneDNN's NHWC
            # kernels (the class docstring; measured in docs/model.md).
            x = x.contiguous(memory_format=torch.channels_last)
        return self.feature_encoder(x)

    def _head(
        self, feats: dict[str, Tensor], f1: Tensor, f2: Tensor, first: slice, like: Tensor
    ) -> list[Tensor]:
        """Correlation of conv3 features f1 against f2 (N, C', h, w), context and decoder;
        ``feats[name][first]`` are the first frames' encoder skips. Flows in ``like``'s dtype,
        cropped to its H x W."""
        h, w = like.shape[-2:]
        corr = F.leaky_relu(self.correlation_fn(f1, f2), self.leaky_slope)
        ctx = self.context_encoder(torch.cat([self.redir(f1), corr], dim=1))
        skips = {
            level: (feats[name][first] if kind == "feature" else ctx[name])
            for level, (kind, name) in self.skip_taps.items()
        }
        top = ctx[list(ctx)[-1]]
        flows = []
        for level, flow in self.decoder(top, skips):
            stride = 2**level
            hs, ws = math.ceil(h / stride), math.ceil(w / stride)
            # Back to the caller's dtype and layout (under bf16 autocast the convs run in bf16).
            flows.append(flow[:, :, :hs, :ws].to(like.dtype).contiguous() * float(stride))
        return flows


def upsample_flow(flow: Tensor, size: Sequence[int]) -> Tensor:
    """Bilinear upsampling of a level's flow (B, 2, h, w) to the input grid size (B, 2, H, W).

    The flows of :class:`FlowNetC` are already in input-grid cells, so values are only
    interpolated, not rescaled; ``size`` must be the size of the grid the model was given.
    """
    if flow.ndim != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must be (B, 2, h, w), got shape {tuple(flow.shape)}")
    size = tuple(int(v) for v in size)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"size must be (H, W) with positive entries, got {size}")
    if tuple(flow.shape[2:]) == size:
        return flow
    return F.interpolate(flow, size=size, mode="bilinear", align_corners=False)


def _bilinear_kernel(size: int) -> Tensor:
    """(size, size) bilinear interpolation kernel, the exact 2x upsampler for 4/2/1 deconvs."""
    centre = (size - 1) / 2
    f = (size + 1) // 2
    t = 1 - (torch.arange(size, dtype=torch.float64) - centre).abs() / f
    return (t[:, None] * t[None, :]).float()


def init_weights(model: nn.Module, *, leaky_slope: float, head_gain: float = 0.0) -> None:
    """Kaiming-normal weights and zero biases (He et al. 2015, as FlowNet's PyTorch ports).

    Flow heads are scaled by ``head_gain``, by default 0: an untrained net predicts exactly
    zero flow. Measured (docs/losses.md): with the heads' random output noise of about 0.1
    cell, the motion and spatial terms, whose robustifier is nearly L1, send gradients some
    100x larger than the data term's and self-supervised training does not leave zero
    flow; from exactly zero flow their residuals, and so their gradients, start at zero
    and the data term leads. The 2-channel flow up-convolutions start as exact bilinear
    2x upsamplers, so the coarse estimate reaches the next level unchanged at first.
    """
    for name, m in model.named_modules():
        if (
            isinstance(m, nn.ConvTranspose2d)
            and m.in_channels == 2
            and m.out_channels == 2
            and m.bias is None
        ):
            with torch.no_grad():
                m.weight.zero_()
                k = _bilinear_kernel(m.kernel_size[0])
                for c in range(2):
                    m.weight[c, c] = k
        elif isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.kaiming_normal_(
                m.weight, a=leaky_slope, mode="fan_in", nonlinearity="leaky_relu"
            )
            if m.bias is not None:
                nn.init.zeros_(m.bias)
            if name.split(".")[-1].startswith("predict_flow"):
                with torch.no_grad():
                    m.weight.mul_(head_gain)


def _cosine_correlation(corr: CorrelationFn, f1: Tensor, f2: Tensor) -> Tensor:
    """``corr`` (a mean over channels) of unit-length features times C: cosine similarity."""
    c = f1.shape[1]
    return corr(F.normalize(f1, dim=1), F.normalize(f2, dim=1)) * float(c)


def build_model(
    config: ModelConfig,
    *,
    correlation_fn: CorrelationFn | None = None,
    channels_last: bool = True,
) -> FlowNetC:
    """FlowNetC for ``config``; every hyperparameter is listed here.

    ``correlation_fn`` replaces the correlation (e.g. ``correlation_reference`` for the
    benchmark); it is called as ``fn(f1, f2, max_displacement=..., stride=...)``.
    ``channels_last`` is the memory layout (see :class:`FlowNetC`), not a hyperparameter.
    """
    ch = partial(scaled_channels, width_mult=config.width_mult)
    slope = config.leaky_slope

    # Shared feature encoder: conv1 7/2 64, conv2 5/2 128, conv3 5/2 256 (FlowNetC).
    feature_layers = [(n, ch(c), k, s) for n, c, k, s in FEATURE_LAYERS]
    feature_encoder = ConvStack(config.in_channels, feature_layers, slope=slope)

    # Correlation on conv3 (kernel 1, max displacement 20, stride 2 -> 441), plus conv_redir
    # 1x1 32 on grid 1's conv3 so the context layers also see grid-1 appearance.
    corr = partial(
        correlation_fn or correlation,
        max_displacement=config.max_displacement,
        stride=config.corr_stride,
    )
    if config.corr_normalise:
        corr = partial(_cosine_correlation, corr)
    redir = _conv(feature_encoder.out_channels, ch(REDIR_CHANNELS), 1, 1, slope)

    # Context encoder conv3_1 .. conv6_1; R (Section V-B, "Receptive Field") drops conv6, conv6_1.
    context_spec = CONTEXT_LAYERS[:-2] if config.reduced_field else CONTEXT_LAYERS
    context_layers = [(n, ch(c), k, s) for n, c, k, s in context_spec]
    context_encoder = ConvStack(
        ch(REDIR_CHANNELS) + config.corr_channels, context_layers, slope=slope
    )

    # Decoder from the deepest level down to 1/4 (conv2 skip), or 1/2 with H (conv1 skip).
    top_level = 5 if config.reduced_field else 6
    finest_level = 1 if config.half_res else 2
    skip_taps = {
        5: ("context", "conv5_1"),
        4: ("context", "conv4_1"),
        3: ("context", "conv3_1"),
        2: ("feature", "conv2"),
        1: ("feature", "conv1"),
    }
    skip_taps = {lv: t for lv, t in skip_taps.items() if finest_level <= lv < top_level}
    layer_channels = dict((n, c) for n, c, _, _ in feature_layers + context_layers)
    skip_channels = {lv: layer_channels[name] for lv, (_, name) in skip_taps.items()}
    deconv_channels = {lv: ch(c) for lv, c in DECONV_CHANNELS.items()}
    decoder = FlowDecoder(
        top_level, context_encoder.out_channels, skip_channels, deconv_channels, slope=slope
    )

    model = FlowNetC(
        feature_encoder=feature_encoder,
        redir=redir,
        context_encoder=context_encoder,
        decoder=decoder,
        correlation_fn=corr,
        in_channels=config.in_channels,
        skip_taps=skip_taps,
        leaky_slope=slope,
        channels_last=channels_last,
    )
    init_weights(model, leaky_slope=slope)
    return model
