"""``flowviz train --config CONFIG.yaml --out RUN_DIR [--steps N] [--device cpu|cuda] [--resume
[--force]] [--init CHECKPOINT]``.

Writes RUN_DIR/config.yaml (the config used), RUN_DIR/train_log.jsonl (one JSON per logged
step: step, loss, each loss term), RUN_DIR/checkpoint.pt (latest, atomic) and
RUN_DIR/final.pt. ``--resume`` refuses a config that differs from RUN_DIR/config.yaml
unless ``--force``; every resume appends a record to RUN_DIR/resume_log.jsonl (step,
changed keys). Stale ``.NAME.tmp-*`` files of a killed write are removed at start.
Under ``torchrun --nproc_per_node N`` it trains with DDP; rank 0 logs and saves. A config name without a path (``id3``) means the config shipped with the package.
A config with ``modality: camera`` (``camera_cpu``) trains the camera networks instead
(:mod:`flowcore.camera.train`: frontend, backend, joint stages; CPU only, no DDP).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    from flowcore.paths import shipped_config_names

    p.add_argument(
        "--config",
        required=True,
        help="YAML config, or the name of a shipped one: " + ", ".join(shipped_config_names()),
    )
    p.add_argument("--out", required=True, type=Path, help="run folder")
    p.add_argument(
        "--steps", type=int, default=None, help="step budget (overrides the schedule's epochs)"
    )
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="default cpu")
    p.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="end this invocation after N steps (resume later)",
    )
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    p.add_argument(
        "--force",
        action="store_true",
        help="with --resume: resume even if the config differs from RUN_DIR/config.yaml "
        "(the change is recorded in RUN_DIR/resume_log.jsonl)",
    )
    p.add_argument("--seed", type=int, default=None, help="override run.seed")
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        metavar="CHECKPOINT",
        help="start from these weights (fresh optimiser, step 0); overrides run.init_checkpoint",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout at the end")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from flowcore.errors import FlowvizError
    from flowcore.train.config import load_train_config, shipped_config_path
    from flowcore.train.loop import train

    cfg_path = Path(args.config)
    if not cfg_path.exists() and "/" not in args.config and not args.config.endswith(".yaml"):
        try:
            cfg_path = shipped_config_path(args.config)
        except FileNotFoundError:
            from flowcore.paths import shipped_config_names

            raise FlowvizError(
                f"{args.config}: no such config file or shipped config (shipped: "
                f"{', '.join(shipped_config_names())})"
            ) from None
    from flowcore.camera.train_config import is_camera_config
    from flowcore.config_io import load_yaml

    camera = is_camera_config(load_yaml(cfg_path))
    from flowcore.camera.train_config import load_camera_train_config

    if camera:
        if args.device != "cpu":
            raise FlowvizError("camera training runs on the CPU only (--device cpu)")
        config = load_camera_train_config(cfg_path)
    else:
        config = load_train_config(cfg_path)
    if args.seed is not None:
        config = dataclasses.replace(config, run=dataclasses.replace(config.run, seed=args.seed))
    if args.init is not None:
        if not args.init.is_file():
            raise FlowvizError(f"{args.init}: --init checkpoint does not exist")
        run_cfg = dataclasses.replace(config.run, init_checkpoint=str(args.init.resolve()))
        config = dataclasses.replace(config, run=run_cfg)
    if args.steps is not None and args.steps <= 0:
        raise FlowvizError(f"--steps must be positive, got {args.steps}")
    if args.force and not args.resume:
        raise FlowvizError("--force goes with --resume (it accepts a changed config)")
    if args.out.exists() and not args.out.is_dir():
        raise FlowvizError(f"{args.out}: exists and is not a folder")
    if (args.out / "checkpoint.pt").exists() and not args.resume:
        raise FlowvizError(
            f"{args.out}: holds a run already; pass --resume to continue it or choose another --out"
        )
    from flowcore.config_io import to_dict
    from flowcore.fileio import ensure_writable_dir, output_errors
    from flowcore.train.resume import (
        check_resume_config,
        record_resume,
        remove_stale_temp_files,
        saved_config,
    )

    main_rank = os.environ.get("RANK", "0") == "0"  # torchrun: every rank runs this
    if main_rank:
        ensure_writable_dir(args.out)
    resuming = args.resume and (args.out / "checkpoint.pt").is_file()
    changes = {}
    if resuming:
        load = load_camera_train_config if camera else load_train_config
        changes = check_resume_config(args.out, to_dict(config), force=args.force, load=load)
        old = saved_config(args.out, load)
        init = (old or {}).get("run", {}).get("init_checkpoint")
        if args.init is None and init != config.run.init_checkpoint:
            # a resumed run ignores it: keep the saved one, so config.yaml still names it
            run_cfg = dataclasses.replace(config.run, init_checkpoint=init)
            config = dataclasses.replace(config, run=run_cfg)
    if main_rank:
        with output_errors(args.out):
            remove_stale_temp_files(args.out)
            if resuming:
                from flowcore.train.checkpoint import load_checkpoint

                step = load_checkpoint(args.out / "checkpoint.pt").extra.get("step", 0)
                record_resume(args.out, step=step, changes=changes, forced=bool(changes))
        if changes:
            print(
                f"flowviz train: warning: resuming {args.out} with a changed config "
                f"({', '.join(changes)}), recorded in resume_log.jsonl",
                file=sys.stderr,
            )
    common = dict(
        steps=args.steps,
        resume=args.resume,
        progress=not args.no_progress,
        stop_after=args.stop_after,
    )
    with output_errors(args.out):
        if camera:
            from flowcore.camera.train import train_camera

            summary = train_camera(config, args.out, **common)
        else:
            summary = train(config, args.out, device=args.device, **common)
    if args.json:
        print(
            json.dumps(
                {
                    "out": str(summary.out_dir),
                    "steps_done": summary.steps_done,
                    "total_steps": summary.total_steps,
                    "final_checkpoint": str(summary.final_checkpoint)
                    if summary.final_checkpoint
                    else None,
                    "last_terms": summary.last_terms,
                }
            )
        )
    else:
        print(f"trained {summary.steps_done} steps -> {summary.final_checkpoint}", file=sys.stderr)
    return 0
