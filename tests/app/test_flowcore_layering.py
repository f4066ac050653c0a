"""flowcore never imports the web stack (DESIGN.md): import all of it in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = ("fastapi", "starlette", "uvicorn", "viser")

SCRIPT = r"""
import importlib, json, pkgutil, sys
import flowcore
failed = {}
for m in pkgutil.walk_packages(flowcore.__path__, "flowcore."):
    if m.name.endswith("__main__"):
        continue  # running it is the CLI, not an import
    try:
        importlib.import_module(m.name)
    except Exception as exc:  # a module another engineer is still writing must not hide a leak
        failed[m.name] = type(exc).__name__
web = sorted({n.split(".")[0] for n in sys.modules} & set(%r))
print(json.dumps({"web": web, "failed": failed, "n": len([n for n in sys.modules if n.startswith("flowcore")])}))
"""


def test_flowcore_and_all_its_submodules_import_no_web_framework():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT % (FORBIDDEN,)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["web"] == [], f"flowcore pulled in {report['web']}"
    assert report["n"] > 20  # the walk really imported the package
    assert "flowcore.viz" not in report["failed"]
