"""Where things live: the shared KITTI test data, the twin cache, shipped files."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def shared_data_dir() -> Path | None:
    """``$FLOWVIZ_SHARED_DATA`` or ``../shared/data`` beside the project root, if it exists."""
    env = os.environ.get("FLOWVIZ_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(PACKAGE_DIR.parent.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


def shipped_config_names() -> list[str]:
    """Names of the configs shipped with the package (``flowcore/configs/*.yaml``), sorted."""
    return sorted(p.stem for p in (PACKAGE_DIR / "configs").glob("*.yaml"))


def cache_dir() -> Path:
    """Root of generated data (twin sequences): ``$FLOWVIZ_CACHE`` or ``~/.cache/flowviz``."""
    env = os.environ.get("FLOWVIZ_CACHE")
    root = Path(env) if env else Path.home() / ".cache" / "flowviz"
    root.mkdir(parents=True, exist_ok=True)
    return root
