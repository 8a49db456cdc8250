"""Shared fixtures: paths of the repository's netlists, and a per-session code cache."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NETLISTS = ROOT / "netlists"
EXAMPLES = NETLISTS / "examples"


@pytest.fixture(scope="session", autouse=True)
def _code_cache(tmp_path_factory):
    """Generated code goes to a cache of the test session unless one is set already."""
    if "ELEVES_CACHE" not in os.environ:
        os.environ["ELEVES_CACHE"] = str(tmp_path_factory.mktemp("eleves-cache"))
    yield
