"""Fixtures of the service tests: services on 127.0.0.1 and a free port, in a thread of the test process."""

from __future__ import annotations

import pytest

from afsp.service import ServiceConfig, ServiceThread
from afsp.service.client import CloudClient


@pytest.fixture(scope="module")
def service():
    """A service without memory and without a token."""
    with ServiceThread(ServiceConfig(host="127.0.0.1")) as running:
        yield running


@pytest.fixture()
def client(service):
    with CloudClient(service.url, token="") as c:
        yield c


@pytest.fixture()
def memory_service(tmp_path):
    """A service with a fresh shared memory file."""
    with ServiceThread(ServiceConfig(host="127.0.0.1", memory=tmp_path / "memory.sqlite")) as running:
        yield running

