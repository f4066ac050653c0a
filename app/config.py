"""Settings of one ``flowviz serve`` process (``flowviz serve --help``, docs/app.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


@dataclass(frozen=True)
class CacheLimits:
    """Bounds of the pair-result cache: whichever is reached first evicts the oldest entry.

    One entry (a 400 x 400 grid pair: 17 MB of arrays, up to 7 MB more once every view is
    rendered for the page and the viewer) is ~24 MB, so the defaults keep at most 48
    frames and 768 MB (about 32 fully rendered frames).
    """

    max_entries: int = 48
    max_mb: float = 768.0

    def __post_init__(self) -> None:
        if self.max_entries < 1 or not self.max_mb > 0:
            raise ValueError(f"cache limits must be positive, got {self}")


@dataclass(frozen=True)
class ServeConfig:
    """Everything ``flowviz serve`` was asked for.

    Attributes:
        seq: sequence id served first (a twin id without ``data_root``).
        data_root: KITTI odometry, tracking or raw root; None serves the synthetic twin.
        checkpoint: model checkpoint; None takes the shipped one (untrained weights, with a
            warning, when this build ships none).
        camera_checkpoint: camera checkpoint (frontend + backend, paper Sec. IV) behind the
            camera flow ``model``; None takes the shipped ``camera.pt`` when this build
            ships one, else the server has no camera network (camera flows dis and gt only).
        host, port: where uvicorn listens (REST API and the page).
        viser_port: where the viser viewer listens (same host).
        cache: result cache bounds.
        prefetch_ahead: frames computed ahead of the current one while playing.
        max_trajectory_compute: most new pairs one trajectory request may compute.
        save_dir: "Save as" writes only inside this folder (None: the working directory at
            start-up), so a request cannot create files elsewhere on the machine.
        long_poll_max_s: longest a ``GET /api/current?after=`` request waits.
        allow_hosts: more names the ``Host`` header may carry (``--allow-host``), beyond
            ``host``, localhost, 127.0.0.1 and ::1 (:mod:`app.security`).
        token: required on every request and the viewer websocket when set (``flowviz
            serve`` sets one when ``host`` is not loopback); never printed by ``repr``.
        max_saves, max_save_mb: most "Save as" checkpoints the save folder may hold, and
            their total size (a client cannot fill the disk).
    """

    seq: str = "09"
    data_root: Path | None = None
    checkpoint: Path | None = None
    camera_checkpoint: Path | None = None
    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    cache: CacheLimits = CacheLimits()
    prefetch_ahead: int = 3
    max_trajectory_compute: int = 16
    save_dir: Path | None = None
    long_poll_max_s: float = 30.0
    allow_hosts: tuple[str, ...] = ()
    token: str | None = field(default=None, repr=False)
    max_saves: int = 20
    max_save_mb: float = 500.0
    precision: str = (
        "auto"  # network inference: auto (bf16 where the CPU has bf16 units) | fp32 | bf16
    )
    # where the network runs: auto (the measured default: PyTorch eager) | pytorch
    # | openvino | onnxruntime; a runtime that is absent or fails its check -> PyTorch
    runtime: str = "auto"

    @property
    def is_loopback(self) -> bool:
        return self.host in LOOPBACK_HOSTS
