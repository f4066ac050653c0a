"""The viser viewer's websocket gets the API's checks: Host, token and Origin.

viser (1.1.1, ``requirements.lock``) has no option to check a handshake: its
``websockets`` server is started with viser's own ``process_request`` (which serves the
viewer's static files). What it does have is the raw connection of each new client
(``WebsockServer._live_connections``) before any message is sent, and a list of connect
callbacks run in order before the message pumps start. :func:`install` puts a callback
first in that list: it reads the handshake's headers and path and, when
:func:`app.security.handshake_refusal` gives a reason, closes the connection with code
1008 (policy violation) before a single scene message goes out.

Both are private names, so :func:`supported` accepts only the viser versions this was
checked against; with any other version ``flowviz serve`` binds the viewer to 127.0.0.1
(docs/reliability.md). The viewer's static files (the JavaScript client, no scene data)
are served without checks either way.
"""

from __future__ import annotations

import logging
from urllib.parse import urlsplit

import viser

from app.security import GuardPolicy, handshake_refusal

log = logging.getLogger("flowviz.app")
CHECKED_VERSIONS = ("1.1.1",)
POLICY_VIOLATION = 1008


def supported() -> bool:
    return viser.__version__ in CHECKED_VERSIONS


def install(server: viser.ViserServer, policy: GuardPolicy, port: int) -> None:
    infra = server._websock_server
    callbacks, live = infra._client_connect_cb, infra._live_connections
    if not isinstance(callbacks, list) or not isinstance(live, dict):
        raise RuntimeError(f"viser {viser.__version__}: no handshake hook")

    async def check(conn) -> None:
        connection = live.get(conn.client_id)
        if connection is None or connection.request is None:
            return
        request = connection.request
        headers = {k.lower(): v for k, v in request.headers.raw_items()}
        reason = handshake_refusal(policy, headers, urlsplit(request.path).query)
        if reason is not None:
            log.warning("viewer websocket on port %d refused: %s", port, reason)
            await connection.close(POLICY_VIOLATION, reason[:120])

    callbacks.insert(0, check)
