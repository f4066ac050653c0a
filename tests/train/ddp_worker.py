"""Run by torchrun in test_train_ddp.py: train the tiny config on the toy sequence and write
this rank's parameter hashes to OUT/rank{R}.json."""

import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from toy_sequence import ToySequence  # noqa: E402

from flowcore.train.config import load_train_config  # noqa: E402
from flowcore.train.data import PairSource  # noqa: E402
from flowcore.train.loop import train  # noqa: E402

out = Path(sys.argv[1])
config = load_train_config(Path(__file__).with_name("tiny.yaml"))
source = PairSource(config.data, config.grid, augment=config.augment, sequences=[ToySequence(6)])
summary = train(config, out / "run", steps=3, progress=False, source=source)
rank = os.environ.get("RANK", "0")
(out / f"rank{rank}.json").write_text(
    json.dumps(
        {
            "initial": summary.initial_params_sha256,
            "final": summary.final_params_sha256,
            "world_size": os.environ.get("WORLD_SIZE"),
        }
    )
)
