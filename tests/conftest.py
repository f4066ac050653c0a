"""Shared fixtures: seeds, the shared KITTI data (skipped when absent), a temp twin cache."""

from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import pytest

from flowcore.paths import shared_data_dir


@pytest.fixture(autouse=True)
def _seed_everything():
    random.seed(0)
    np.random.seed(0)
    try:
        import torch

        torch.manual_seed(0)
    except ImportError:
        pass


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory):
    os.environ.setdefault("FLOWVIZ_CACHE", str(tmp_path_factory.mktemp("flowviz_cache")))


@pytest.fixture
def shared_kitti() -> Path:
    """``../shared/data/kitti``; the test is skipped when the shared data is absent."""
    root = shared_data_dir()
    if root is None or not (root / "kitti").is_dir():
        pytest.skip("shared KITTI data absent (../shared/data or $FLOWVIZ_SHARED_DATA)")
    return root / "kitti"
