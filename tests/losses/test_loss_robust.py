"""rho and eps in the paper's form, pinned to hand-computed values."""

from __future__ import annotations

import math

import torch

from flowcore.losses import eps, rho


def test_rho_pinned_values():
    x = torch.tensor([0.0, 1.0, 3.0, 100.0], dtype=torch.float64)
    expected = torch.tensor(
        [10 ** (-1.35), 1.001**0.45, 3.001**0.45, 100.001**0.45], dtype=torch.float64
    )
    torch.testing.assert_close(rho(x), expected, rtol=1e-12, atol=0)
    assert math.isclose(
        float(rho(torch.tensor(0.0, dtype=torch.float64))), 0.04466835921509631, rel_tol=1e-12
    )


def test_rho_takes_squared_norms_not_unflows_form():
    r = torch.tensor(2.0, dtype=torch.float64)
    assert math.isclose(float(rho(r**2)), 4.001**0.45, rel_tol=1e-12)
    assert not math.isclose(float(rho(r**2)), (4.0 + 1e-6) ** 0.45, rel_tol=1e-6)


def test_eps_pinned_values():
    m = torch.tensor([1.0, 0.0, 0.5], dtype=torch.float64)
    expected = torch.tensor([10 ** (-1.35), 1.001**0.45, 0.251**0.45], dtype=torch.float64)
    torch.testing.assert_close(eps(m), expected, rtol=1e-12, atol=0)


def test_rho_gradient_finite_at_zero():
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    rho(x).sum().backward()
    torch.testing.assert_close(
        x.grad, torch.full((3,), 0.45 * 1e-3 ** (-0.55), dtype=torch.float64)
    )
