"""``flowviz serve --seq 09 [--data KITTI_ROOT] [--checkpoint CKPT] [--camera-checkpoint
CKPT] [--host 127.0.0.1] [--port 8000] [--viser-port 8080]`` (docs/app.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.config import ServeConfig
from flowcore.train.default import CHECKPOINT_HELP

DEFAULT_PORT = 8000
DEFAULT_VISER_PORT = 8080

EPILOG = f"""\
data layouts (--data ROOT; without it --seq NN is the synthetic twin NN, 00-21):
  KITTI odometry  ROOT/sequences/NN/velodyne/NNNNNN.bin + calib.txt [+ times.txt, image_2/]
                  [+ ROOT/poses/NN.txt]; --seq NN. Without poses (sequences 11-21, your own
                  drive) frames and views work; the reference trajectory and the metrics that
                  need it are null, with the reason.
  KITTI tracking  ROOT/training/velodyne/NNNN/ + oxts/NNNN.txt + calib/NNNN.txt
                  [+ label_02/NNNN.txt, image_02/NNNN/]; --seq NNNN. Poses from oxts.
  KITTI raw       ROOT/DATE/DATE_drive_NNNN_sync/velodyne_points/data/*.bin + oxts/data/*.txt
                  [+ image_02/data/] and ROOT/DATE/calib_velo_to_cam.txt, calib_imu_to_velo.txt,
                  calib_cam_to_cam.txt (pykitti's raw layout); --seq DATE_drive_NNNN_sync.
                  Poses from oxts. ROOT may also be the DATE folder itself.
  A sequence is checked when it is opened: one that cannot be served (no scans, no
  calib.txt, a bad file) stops the start with one line naming the file (exit 2). The page
  lists every sequence of ROOT and the twins (as twin-NN beside a KITTI root).

ports: the page and REST API on --port (default {DEFAULT_PORT}), the 3D viewer on --viser-port
(default {DEFAULT_VISER_PORT}), both on --host (default 127.0.0.1: this machine only).
docs: docs/app.md (the app and its REST API), docs/evaluation.md (the metrics).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from flowcore.sources import DATA_ROOT_HELP

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    p.add_argument(
        "--seq",
        default="09",
        help="sequence id served first (default 09): the twin NN without --data; with it NN "
        "(odometry), NNNN (tracking) or DATE_drive_NNNN_sync (raw)",
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        metavar="KITTI_ROOT",
        help=DATA_ROOT_HELP + "; default: the synthetic twin",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        metavar="CKPT",
        help=CHECKPOINT_HELP,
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
    p.add_argument(
        "--port",
        type=_port,
        default=DEFAULT_PORT,
        help=f"REST API and page port (default {DEFAULT_PORT})",
    )
    p.add_argument(
        "--viser-port",
        type=_port,
        default=DEFAULT_VISER_PORT,
        help=f"3D viewer port (default {DEFAULT_VISER_PORT})",
    )
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default="auto",
        help="network inference precision (default auto: bf16 autocast where the CPU has bf16 units)",
    )
    p.add_argument(
        "--runtime",
        choices=("auto", "pytorch", "openvino", "onnxruntime"),
        default="auto",
        help="where the network runs (default auto: the measured default, PyTorch eager; one "
        "that is absent or fails its check against PyTorch falls back to PyTorch)",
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
    from app.bootstrap import build_services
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
        runtime=args.runtime,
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
    # FlowvizError (bad root, bad checkpoint, bad camera checkpoint) -> one-line message, exit 2
    services = build_services(config)
    return serve(services, config, end_process=True)
