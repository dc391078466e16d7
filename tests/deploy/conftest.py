"""Shared paths and helpers of the deployment tests (Dockerfile, compose, Kubernetes)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).parent))


def tool(name: str) -> str | None:
    """A command from this Python environment's bin/ first (pip-installed tools), else PATH."""
    local = Path(sys.executable).parent / name
    return str(local) if local.exists() else shutil.which(name)


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT
