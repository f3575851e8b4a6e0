"""bench/bench_learn.py scores every val target once, in about n / w windows per sequence."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_learn import consecutive_windows  # noqa: E402


@pytest.mark.parametrize("n", [2, 10, 1023, 1024, 1025, 1031, 5000, 36864])
def test_consecutive_windows_score_each_target_once_from_segment_boundaries(n):
    w = 1024
    wins = consecutive_windows(n, w)
    scored = []
    for o, first in wins:
        assert o % 6 == 0 and o < first <= o + w - 1  # the window holds the token before its first target
        scored += range(first, min(o + w, n))
    assert scored == list(range(1, n))
    # consecutive: at most one window per (w - 6) new targets, plus the first and the last
    assert len(wins) <= (n - 1) // (w - 6) + 2
    if n > w:
        assert len(wins) >= 2
