"""Run uvicorn (REST API + page) and viser (3D viewer) in one process around one state.

``AppServer.start()`` starts both in background threads (tests and the benchmark use
that); ``serve()`` runs uvicorn in the foreground so that Ctrl-C stops it, then stops the
viewer, viser, the player and the prefetcher, in that order.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time

import uvicorn
import viser

from app import viser_guard
from app.config import ServeConfig
from app.main import create_app, guard_policy
from app.services import Services
from app.viewer.viewer import Viewer

log = logging.getLogger("flowviz.app")
GRACEFUL_SHUTDOWN_S = 2


class _Uvicorn(uvicorn.Server):
    """uvicorn that ends the open long-polls first when it is asked to stop (Ctrl-C,
    SIGTERM, :meth:`AppServer.stop`): they answer ``closing`` at once instead of being
    cancelled after the graceful timeout (an HTTP 500 and a CancelledError traceback)."""

    def __init__(self, config: uvicorn.Config, on_exit):
        super().__init__(config)
        self._on_exit = on_exit

    def handle_exit(self, sig, frame) -> None:
        self._on_exit()
        super().handle_exit(sig, frame)


class AppServer:
    def __init__(self, services: Services, config: ServeConfig):
        self.services = services
        self.state = services.state
        self.config = config
        # The viewer's websocket is checked like the API (Host, Origin, token) when viser's
        # handshake can be reached (app.viser_guard); otherwise it is bound to loopback.
        self.viser_guarded = viser_guard.supported()
        viser_host = config.host if self.viser_guarded else "127.0.0.1"
        self.viser = viser.ViserServer(host=viser_host, port=config.viser_port, verbose=False)
        self.viewer_port = self.viser.get_port()
        if self.viser_guarded:
            viser_guard.install(self.viser, guard_policy(config), self.viewer_port)
        elif not config.is_loopback:
            log.warning(
                "viser %s: its websocket handshake cannot be checked; the 3D viewer is bound "
                "to 127.0.0.1 only",
                viser.__version__,
            )
        self.viewer = Viewer(services, self.viser)
        self.app = create_app(services, viewer_port=self.viewer_port, policy=guard_policy(config))
        self.uvicorn = _Uvicorn(
            uvicorn.Config(
                self.app,
                host=config.host,
                port=config.port,
                log_level="warning",
                access_log=False,
                # Open pages hold long-polls (up to 30 s): they must not delay Ctrl-C.
                timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
            ),
            on_exit=self.state.end_polls,
        )
        self._thread: threading.Thread | None = None

    @property
    def urls(self) -> tuple[str, str]:
        """The dashboard's URL (with ``?token=`` when one is required) and the viewer's.

        The viser client drops the page's query when it opens its websocket, so the viewer
        gets the token from the cookie the dashboard sets (cookies are per host, not per
        port): open the dashboard URL first."""
        host = f"[{self.config.host}]" if ":" in self.config.host else self.config.host
        query = "" if self.config.token is None else f"?token={self.config.token}"
        viewer_host = host if self.viser_guarded else "127.0.0.1"
        return (
            f"http://{host}:{self.config.port}/{query}",
            f"http://{viewer_host}:{self.viewer_port}/",
        )

    def start(self, *, timeout_s: float = 30.0) -> None:
        """uvicorn in a thread; returns once it accepts connections."""
        self._thread = threading.Thread(
            target=self.uvicorn.run, name="flowviz-uvicorn", daemon=True
        )
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.uvicorn.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(
                    f"uvicorn did not start on {self.config.host}:{self.config.port}"
                )
            time.sleep(0.02)

    def run_foreground(self) -> None:
        self.uvicorn.run()  # installs the SIGINT/SIGTERM handlers; returns on Ctrl-C

    def stop(self) -> None:
        self.state.end_polls()
        self.uvicorn.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.viewer.close()
        self.viser.stop()
        self.services.close()


def serve(services: Services, config: ServeConfig, *, end_process: bool = False) -> int:
    """Serve until Ctrl-C (or SIGTERM); 0 once both servers and every thread stopped.

    ``end_process`` (``flowviz serve``): then end the process at once with ``os._exit``:
    everything was stopped and flushed, and the interpreter's own teardown of torch, viser
    and the loaded data takes seconds (2.5-6 s measured on this machine) for nothing."""
    server = AppServer(services, config)
    page, viewer = server.urls
    print(f"flowviz: dashboard   {page}", file=sys.stderr)
    print(f"flowviz: 3D viewer   {viewer}", file=sys.stderr)
    if config.token is not None:
        print(
            "flowviz: open the dashboard URL first: it keeps the token for the viewer too",
            file=sys.stderr,
        )
    print("flowviz: press Ctrl-C to stop", file=sys.stderr)
    try:
        server.run_foreground()
    except KeyboardInterrupt:
        pass  # uvicorn re-raises the Ctrl-C it handled once it has shut down: the normal way out
    finally:
        server.stop()
        print("flowviz: stopped", file=sys.stderr)
    if end_process:
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0
