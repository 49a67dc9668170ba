"""Unit tests of the bag analysis's pure helpers (no bag, no ROS)."""

from __future__ import annotations

from delta_bringup_scripts.bag.analyze import _common_span


def test_common_span_trims_only_the_edges_some_stream_lacks() -> None:
    stamps = list(range(10))
    # the recorder's tool-position subscription started two periods late and ended one early;
    # period 5's message was lost in the middle
    ee = {s: None for s in range(2, 9) if s != 5}
    setpoints = {s: None for s in range(1, 10)}
    assert _common_span(stamps, ee, setpoints) == [2, 3, 4, 5, 6, 7, 8]  # the lost one stays
    assert _common_span(stamps, {s: None for s in stamps}) == stamps
    # no stamp complete: nothing to trim to, the stamps are returned (the figures say "not recorded")
    assert _common_span(stamps, {}) == stamps
