"""``flowviz serve --seq 09 [--data KITTI_ROOT] [--checkpoint CKPT] [--camera-checkpoint
CKPT] [--host 127.0.0.1] [--port 8000] [--viser-port 8080]`` (DESIGN.md command-line
contract)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.config import ServeConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seq", default="09", help="sequence id (the synthetic twin NN without --data)")
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="KITTI_ROOT",
        help="KITTI odometry or tracking root",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        metavar="CKPT",
        help="model checkpoint (default: shipped)",
    )
    p.add_argument(
        "--camera-checkpoint",
        type=Path,
        default=None,
        metavar="CKPT",
        help="camera network checkpoint behind the camera flow 'model' (default: the shipped "
        "camera.pt when this build ships one, else no camera network)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only)",
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="HOST",
        help="another name the Host header may carry (repeatable); the bound address, "
        "localhost, 127.0.0.1 and ::1 always are",
    )
    p.add_argument("--port", type=_port, default=8000, help="REST API and dashboard port")
    p.add_argument("--viser-port", type=_port, default=8080, help="3D viewer port")
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default="auto",
        help="network inference precision (auto: bf16 autocast where the CPU has bf16 units)",
    )


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range 1..65535: {port}")
    return port


def run(args: argparse.Namespace) -> int:
    from app.bootstrap import build_state
    from app.catalogue import normalise_seq_id
    from app.server import serve

    try:
        seq = normalise_seq_id(args.seq)
    except ValueError as exc:
        print(f"flowviz serve: {exc}", file=sys.stderr)
        return 2
    if args.port == args.viser_port:
        print(f"flowviz serve: --port and --viser-port are both {args.port}", file=sys.stderr)
        return 2
    if args.camera_checkpoint is not None and not args.camera_checkpoint.is_file():
        print(
            f"flowviz serve: --camera-checkpoint {args.camera_checkpoint}: no such file",
            file=sys.stderr,
        )
        return 2
    from app.config import LOOPBACK_HOSTS
    from app.security import new_token

    config = ServeConfig(
        seq=seq,
        data_root=args.data,
        checkpoint=args.checkpoint,
        camera_checkpoint=args.camera_checkpoint,
        host=args.host,
        port=args.port,
        viser_port=args.viser_port,
        precision=args.precision,
        allow_hosts=tuple(args.allow_host),
        token=None if args.host in LOOPBACK_HOSTS else new_token(),
    )
    if not config.is_loopback:
        print(
            f"flowviz serve: binding {config.host}: every request needs the token in the "
            "dashboard URL below (open it once; the page keeps it in a cookie)",
            file=sys.stderr,
        )
    print(f"flowviz serve: loading sequence {seq} and the model ...", file=sys.stderr)
    state = build_state(
        config
    )  # FlowvizError (bad root, bad checkpoint, bad camera checkpoint) -> one-line message, exit 2
    return serve(state, config)
