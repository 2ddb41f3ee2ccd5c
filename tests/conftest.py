"""Shared fixtures: tiny randomly initialised bundles, built once per test session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))


@pytest.fixture(scope="session")
def fixture_bundles(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    import make_bundles

    out = tmp_path_factory.mktemp("bundles")
    return {"grid": make_bundles.make_grid(out), "object": make_bundles.make_object(out)}


@pytest.fixture(scope="session")
def grid_bundle(fixture_bundles: dict[str, Path]) -> Path:
    return fixture_bundles["grid"]


@pytest.fixture(scope="session")
def object_bundle(fixture_bundles: dict[str, Path]) -> Path:
    return fixture_bundles["object"]
