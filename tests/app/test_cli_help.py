"""What ``flowviz --help``, ``flowviz serve --help`` and ``flowviz train --help`` tell a new
user, and that the page points to docs this repository has (issue 17)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.cli_serve import DEFAULT_PORT, DEFAULT_VISER_PORT
from flowcore.cli import COMMANDS, DOCS, main
from flowcore.paths import PACKAGE_DIR

REPO = Path(__file__).resolve().parents[2]


def _help(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def _named_docs(text: str) -> set[str]:
    return set(re.findall(r"\b(?:docs/[\w.-]+\.md|README\.md|DESIGN\.md)\b", text))


def test_top_level_help_points_to_the_projects_own_docs(capsys):
    text = _help(capsys)
    named = _named_docs(text)
    assert "DESIGN.md" not in text and "README.md" in named
    assert set(DOCS) == set(COMMANDS)  # every command has its page
    for doc in named:
        assert (REPO / doc).is_file(), doc
    for name in COMMANDS:
        assert re.search(rf"^  {re.escape(name)}\s+docs/", text, re.M), name


def test_the_page_points_to_docs_in_the_repository():
    js = (REPO / "static/app.js").read_text()
    assert "DESIGN.md" not in js
    named = _named_docs(js)
    assert named and all((REPO / doc).is_file() for doc in named)


def test_serve_help_states_the_layouts_and_the_port_defaults(capsys):
    text = _help(capsys, "serve")
    for layout in (
        "sequences/NN/velodyne",
        "calib.txt",
        "poses/NN.txt",
        "training/velodyne/NNNN",
        "oxts",
        "DATE/DATE_drive_NNNN_sync/velodyne_points",
        "calib_velo_to_cam.txt",
        "calib_imu_to_velo.txt",
        "calib_cam_to_cam.txt",
        "--seq DATE_drive_NNNN_sync",
    ):
        assert layout in text, layout
    flat = " ".join(text.split())  # argparse wraps the flag help
    assert f"--port PORT REST API and page port (default {DEFAULT_PORT})" in flat
    assert f"3D viewer port (default {DEFAULT_VISER_PORT})" in flat
    assert "default 127.0.0.1" in flat


def test_train_help_lists_every_shipped_config(capsys):
    flat = " ".join(_help(capsys, "train").split())
    shipped = sorted(p.stem for p in (PACKAGE_DIR / "configs").glob("*.yaml"))
    assert len(shipped) > 5
    for name in shipped:
        assert re.search(rf"[ :,]{re.escape(name)}(,|\s|$)", flat), name


def test_an_unknown_config_name_lists_the_shipped_ones(tmp_path, capsys):
    assert main(["train", "--config", "id9", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("flowviz train: id9: no such config file") and "default_cpu_aug" in err
