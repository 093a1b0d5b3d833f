"""What every test may use: a few simulated pushes, collected once per test process.

At the repository root, so that pytest puts the root (with the packages) first on the
import path: ``tests/forward_models/`` must not shadow ``forward_models``.

A :class:`~forward_models.KeptStillWarning` fails a test unless the test expects it
(``pytest.warns``) or silences it on purpose: a test that keeps objects still by accident
should say so. (The evaluation tests' row factory is ``tests/evaluation/rows.py``.)
"""

from __future__ import annotations

import pytest

from push_envs.data import PushDataset, collect


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test fails on a kept-still warning it does not expect."""
    for item in items:
        item.add_marker(
            pytest.mark.filterwarnings("error::forward_models.KeptStillWarning"), append=False
        )


@pytest.fixture(scope="session")
def box_pushes() -> PushDataset:
    """Six ideal pushes of the box."""
    return collect("PushBox-v0", 6, seed=7, progress=False)


@pytest.fixture(scope="session")
def cylinder_pushes() -> PushDataset:
    """Three ideal pushes of the cylinder."""
    return collect("PushCylinder-v0", 3, seed=8, progress=False)
