"""Run the whole pipeline on one twin frame pair and print the fitted motion, the loss
terms and the metrics against the twin's ground truth.

    python examples/02_frame_pair.py --frame 10
"""

from __future__ import annotations

import argparse

import numpy as np

from flowcore.errors import FlowvizError
from flowcore.pipeline import FlowPipeline
from flowcore.sim.twin import open_twin


def main(seq: str = "09", frame: int = 10) -> None:
    twin = open_twin(seq)
    try:
        pipeline = FlowPipeline.from_checkpoint(None)
    except FlowvizError as exc:
        print(f"untrained weights ({exc})")
        pipeline = FlowPipeline.untrained()
    result = pipeline.run(twin.frame(frame - 1), twin.frame(frame))
    np.set_printoptions(precision=3, suppress=True)
    print("T_2_from_1 (fitted):\n", result.T_2_from_1)
    print("losses:", {k: round(v, 4) for k, v in result.losses.items() if "_" not in k})
    print("metrics:", {k: v for k, v in result.metrics.items()})
    print("timings ms:", result.timings_ms)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seq", default="09")
    p.add_argument("--frame", type=int, default=10)
    a = p.parse_args()
    main(a.seq, a.frame)
