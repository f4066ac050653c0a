"""Fixtures for the app tests: the state on the small street and a TestClient on the app."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from appfixtures import make_state
from fastapi.testclient import TestClient

from app.main import create_app
from app.state import AppState


@pytest.fixture
def state(tmp_path) -> Iterator[AppState]:
    s = make_state(save_dir=tmp_path)
    yield s
    s.close()


@pytest.fixture
def client(state: AppState) -> Iterator[TestClient]:
    with TestClient(
        create_app(state, viewer_port=None),
        base_url="http://127.0.0.1",
        raise_server_exceptions=False,
    ) as c:
        yield c
