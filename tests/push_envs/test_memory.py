"""A job's peak memory (push_envs.memory)."""

from __future__ import annotations

import time

import numpy as np

from push_envs.memory import PeakMemory, resident_mb


def test_the_peak_sees_an_allocation_freed_before_the_end():
    before = resident_mb()
    with PeakMemory() as memory:
        block = np.ones(25_000_000)  # 200 MB, touched
        time.sleep(0.3)
        del block
    assert memory.peak_mb - before > 150
    assert resident_mb() < memory.peak_mb - 100  # it was freed: a peak, not the end state


def test_a_quiet_block_peaks_near_where_it_started():
    with PeakMemory() as memory:
        time.sleep(0.1)
    assert abs(memory.peak_mb - resident_mb()) < 50
