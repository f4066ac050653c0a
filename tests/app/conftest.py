"""Fixtures for the app tests: the state on the small street and a TestClient on the app."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from appfixtures import make_services
from fastapi.testclient import TestClient

from app.main import create_app
from app.services import Services
from app.state import AppState


@pytest.fixture
def services(tmp_path) -> Iterator[Services]:
    s = make_services(save_dir=tmp_path)
    yield s
    s.close()


@pytest.fixture
def state(services: Services) -> AppState:
    return services.state


@pytest.fixture
def client(services: Services) -> Iterator[TestClient]:
    with TestClient(
        create_app(services, viewer_port=None),
        base_url="http://127.0.0.1",
        raise_server_exceptions=False,
    ) as c:
        yield c
