"""Fixtures shared by the closed-loop tests."""

from __future__ import annotations

import pytest
from test_service import Procs


@pytest.fixture
def procs(tmp_path):
    """The test's subprocesses (tests/test_service.py's Procs), always stopped after it."""
    ps = Procs(tmp_path)
    yield ps
    ps.stop_all()
