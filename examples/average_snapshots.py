"""Average the weights of a run's snapshots into one checkpoint (docs/campaign.md, "Weight
averaging"; :mod:`flowcore.train.averaging`).

    python examples/average_snapshots.py OUT.pt RUN/step_000300.pt RUN/step_000400.pt ...
    python examples/average_snapshots.py OUT.pt --run RUN --from 300 --to 700

Then validate OUT.pt like any snapshot: ``flowviz eval --seq 08 --frames 0:100 --checkpoint
OUT.pt`` (twin 08 is the validation sequence; 09 and 10 are reported, never chosen on).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from flowcore.train.averaging import average_checkpoints
from flowcore.train.checkpoint import CheckpointError


def snapshots(run: Path, first: int, last: int) -> list[Path]:
    """RUN/step_NNNNNN.pt with first <= N <= last, in step order."""
    found = []
    for p in run.glob("step_*.pt"):
        m = re.fullmatch(r"step_(\d+)\.pt", p.name)
        if m and first <= int(m.group(1)) <= last:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("checkpoints", nargs="*", type=Path)
    ap.add_argument("--run", type=Path, help="a training run's folder (its step_*.pt)")
    ap.add_argument("--from", dest="first", type=int, default=0)
    ap.add_argument("--to", dest="last", type=int, default=10**9)
    args = ap.parse_args()
    paths = list(args.checkpoints)
    if args.run is not None:
        paths += snapshots(args.run, args.first, args.last)
    if not paths:
        print("average_snapshots: no checkpoint given or found", file=sys.stderr)
        return 2
    try:
        out = average_checkpoints(paths, args.out)
    except CheckpointError as exc:
        print(f"average_snapshots: {exc}", file=sys.stderr)
        return 2
    print(f"{out}: the mean of {len(paths)} checkpoints: " + ", ".join(p.name for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
