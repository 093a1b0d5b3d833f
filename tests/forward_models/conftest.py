"""Shared data for the forward-model tests: a few simulated pushes, collected once."""

from __future__ import annotations

import pytest

from push_envs.data import PushDataset, collect


@pytest.fixture(scope="session")
def box_pushes() -> PushDataset:
    return collect("PushBox-v0", 6, seed=7, progress=False)


@pytest.fixture(scope="session")
def cylinder_pushes() -> PushDataset:
    return collect("PushCylinder-v0", 3, seed=8, progress=False)
