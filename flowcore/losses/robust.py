"""The robustifier and the mask regulariser of the paper's Sec. III-A.

    rho(x) = (x + 1e-3)^0.45       applied to SQUARED norms (generalised Charbonnier, Eq. 6)
    eps(m) = rho((1 - m)^2)        added for every mask so that none collapses to 0 (Eq. 7)

UnFlow's code uses (x^2 + 1e-6)^0.45 on the unsquared residual; the paper's form, used
here, differs from it (rho(0) = 1e-3^0.45 ~ 0.0447 rather than 1e-6^0.45 ~ 0.002).
"""

from __future__ import annotations

import torch

RHO_OFFSET = 1e-3
RHO_EXPONENT = 0.45


def rho(squared_norm: torch.Tensor) -> torch.Tensor:
    """rho(x) = (x + 1e-3)^0.45, elementwise; ``x`` is a squared norm (>= 0), any shape."""
    return (squared_norm + RHO_OFFSET).pow(RHO_EXPONENT)


def eps(mask: torch.Tensor) -> torch.Tensor:
    """eps(m) = rho((1 - m)^2), elementwise; ``mask`` in [0, 1], any shape.

    eps(1) = rho(0) ~ 0.0447 (its minimum), eps(0) = rho(1) ~ 1.00045.
    """
    return rho((1.0 - mask).square())
