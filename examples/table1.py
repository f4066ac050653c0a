"""Evaluate the Table I runs and the default checkpoint on twin 09; plot training curves.

The commands that produce the runs are in docs/results.md. This script then runs, for
each run folder, exactly the CLI a user would run,

    flowviz eval --seq 09 --frames A:B --checkpoint RUN/final.pt --json

plus one ``--baselines`` evaluation, writes every row to ``--out`` (JSON), plots the
loss terms of every run's ``train_log.jsonl`` (rolling mean) to ``--curves`` (PNG) and
prints the table rows as Markdown.

    python examples/table1.py --runs runs/table1 --default runs/default \
        --frames 0:300 --out docs/results/table1.json --curves docs/results/curves.png
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

COLUMNS = (
    ("ARE 1e-3 deg/m", "are_1e3_deg_per_m", "{:.1f}"),
    ("ATE %", "ate_pct", "{:.2f}"),
    ("IoU %", "iou_pct", "{:.1f}"),
    ("ms / pair", "ms_per_pair", "{:.0f}"),
    ("EPE static m", "epe_static", "{:.3f}"),
    ("EPE moving m", "epe_moving", "{:.3f}"),
    ("moving IoU %", "moving_iou_pct", "{:.1f}"),
)


def run_eval(
    checkpoint: Path, frames: str, *, baselines: bool = False, tile_cells: int | None = None
) -> dict:
    cmd = [
        "flowviz",
        "eval",
        "--seq",
        "09",
        "--frames",
        frames,
        "--checkpoint",
        str(checkpoint),
        "--json",
    ]
    if baselines:
        cmd.append("--baselines")
    if tile_cells is not None:
        cmd += ["--tile-cells", str(tile_cells)]
    print("$", " ".join(cmd), file=sys.stderr, flush=True)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def markdown_row(name: str, row: dict) -> str:
    cells = []
    for _, key, fmt in COLUMNS:
        v = row.get(key)
        cells.append("-" if v is None else fmt.format(v))
    return f"| {name} | " + " | ".join(cells) + " |"


def plot_curves(runs: dict[str, Path], path: Path, window: int = 25) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    terms = ("data", "motion", "spatial")
    fig, axes = plt.subplots(1, len(terms), figsize=(15, 4))
    for name, run in runs.items():
        log = run / "train_log.jsonl"
        if not log.is_file():
            continue
        rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        steps = np.array([r["step"] for r in rows])
        for ax, term in zip(axes, terms, strict=True):
            y = np.array([r[term] for r in rows], dtype=float)
            if len(y) >= window:
                y = np.convolve(y, np.ones(window) / window, mode="valid")
                x = steps[window - 1 :]
            else:
                x = steps
            ax.plot(x, y, label=name)
    for ax, term in zip(axes, terms, strict=True):
        ax.set_title(f"{term} term (before its weight), rolling mean of {window} steps")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, required=True, help="folder with id1 ... id5 run folders")
    p.add_argument("--default", type=Path, help="run folder of the default checkpoint")
    p.add_argument("--frames", default="0:300")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--curves", type=Path, required=True)
    p.add_argument(
        "--tile-cells",
        type=int,
        default=None,
        help="passed to flowviz eval (runs trained before checkpoints recorded their window)",
    )
    p.add_argument("--no-baselines", action="store_true", help="no baseline rows")
    args = p.parse_args(argv)

    runs = {f"id{i}": args.runs / f"id{i}" for i in range(1, 6)}
    if args.default is not None:
        runs["default"] = args.default
    results: dict[str, dict] = {}
    for name, run in runs.items():
        ckpt = run / "final.pt"
        if not ckpt.is_file():
            print(f"{name}: no {ckpt}, skipped", file=sys.stderr)
            continue
        results[name] = run_eval(
            ckpt,
            args.frames,
            baselines=(name == "default" and not args.no_baselines),
            tile_cells=args.tile_cells,
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    plot_curves(runs, args.curves)

    print("| method | " + " | ".join(c for c, _, _ in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for name, res in results.items():
        for row in res["rows"]:
            label = name if row["method"] == "model" else row["method"]
            print(markdown_row(label, row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
