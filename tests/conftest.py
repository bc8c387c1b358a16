"""Shared fixtures: the repository root and the paper scenario (loaded once)."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """scenarios/paper.toml as loaded by the runtime (Scenario is frozen: safe to share)."""
    return load_scenario("paper")
