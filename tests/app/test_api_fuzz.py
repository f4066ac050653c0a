"""Schema-driven fuzzing of the app's own OpenAPI (schemathesis): no request yields a 5xx.

Bounded: a few dozen generated requests per operation, no shrinking, a time limit per
example. The app runs on the small street; long-polls are capped at 50 ms and Save-as
writes only inside this test's temp folder.
"""

from __future__ import annotations

import time
import urllib.parse

import pytest

schemathesis = pytest.importorskip("schemathesis")
from appfixtures import make_services  # noqa: E402
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from app.main import create_app  # noqa: E402
from app.security import GuardPolicy  # noqa: E402
from app.views import VIEW_NAMES  # noqa: E402

_STATE = {}


def _app():
    import tempfile
    from pathlib import Path

    if "app" not in _STATE:
        save_dir = Path(tempfile.mkdtemp(prefix="flowviz-fuzz-"))
        services = make_services(save_dir=save_dir, long_poll_max_s=0.05)
        # schemathesis calls the ASGI app as host "testserver"
        policy = GuardPolicy.for_bind("127.0.0.1", ("testserver",))
        _STATE.update(services=services, app=create_app(services, policy=policy), save_dir=save_dir)
    return _STATE["app"]


schema = schemathesis.openapi.from_asgi("/openapi.json", _app())


@pytest.fixture(scope="module", autouse=True)
def _close_state():
    yield
    services = _STATE.get("services")
    if services is not None:
        deadline = time.monotonic() + 60
        while services.state.jobs.running() is not None and time.monotonic() < deadline:
            time.sleep(0.1)
        services.close()


@schema.parametrize()
@settings(
    max_examples=25,
    deadline=None,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_no_request_yields_a_server_error(case):
    response = case.call()
    assert response.status_code < 500, (
        case.method,
        case.formatted_path,
        case.query,
        case.body,
        response.text[:300],
    )
    content_type = response.headers.get("content-type", [""])
    content_type = content_type[0] if isinstance(content_type, list) else content_type
    if response.status_code not in (204, 304):  # 204: OPTIONS
        assert content_type.startswith(("application/json", "image/png")), (
            case.formatted_path,
            content_type,
        )


# The generated ids above rarely hit the served sequence; this drives its frame and tuning
# endpoints with random frames, view names and JSON bodies.
JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.integers()
    | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=10), inner, max_size=3)
    ),
    max_leaves=6,
)
BODY_KEYS = st.sampled_from(
    [
        "frame",
        "seq",
        "step",
        "playing",
        "fps",
        "w_data",
        "w_motion",
        "steps",
        "lr",
        "sigma_cells",
        "path",
        "depth",
        "flow",
        "modality",
        "cells",
    ]
)


@given(
    frame=st.integers(-3, 12),
    view=st.sampled_from(sorted(VIEW_NAMES)) | st.text(min_size=1, max_size=16),
    method_url=st.sampled_from(
        [
            ("PUT", "/api/current"),
            ("PUT", "/api/loss-weights"),
            ("PUT", "/api/finetune/settings"),
            ("POST", "/api/extract"),
        ]
    ),
    body=st.dictionaries(BODY_KEYS, JSON, max_size=4) | JSON,
)
@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_served_sequence_endpoints_never_fail_with_5xx(frame, view, method_url, body):
    from fastapi.testclient import TestClient

    client = TestClient(_app(), base_url="http://127.0.0.1", raise_server_exceptions=False)
    quoted = urllib.parse.quote(view, safe="")
    for url in (
        f"/api/sequences/09/frames/{frame}/result",
        f"/api/sequences/09/frames/{frame}/boxes",
        f"/api/sequences/09/frames/{frame}/views/{quoted}.png",
    ):
        r = client.get(url)
        assert r.status_code < 500, (url, r.text[:200])
    method, url = method_url
    r = client.request(method, url, json=body)
    assert r.status_code < 500, (url, body, r.text[:200])
