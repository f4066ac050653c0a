"""Twins built once per test session: building one takes a second or two."""

from __future__ import annotations

import pytest

from flowcore.sim import build


@pytest.fixture(scope="session")
def twin09():
    """Procedural twin 09, seed 0 (residential, 1591 frames)."""
    return build.procedural("09", 0)


@pytest.fixture(scope="session")
def twin04():
    """Procedural twin 04, seed 0 (rural, 271 frames: the cheapest to open)."""
    return build.procedural("04", 0)
