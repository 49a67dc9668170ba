"""DriverClock: the drivers' timestamps on the host's clock, from PING/PONG and STATUS arrivals."""

from __future__ import annotations

import numpy as np
import pytest

from delta_description.errors import ParameterError
from delta_sim.hardware.clock import MAX_LAG_S, DriverClock

#: host = driver + OFFSET (the emulator's clock started 12.3 s after the host's origin)
OFFSET_S = 12.345678
PERIOD_S = 0.001


def _feed(clock: DriverClock, rng: np.random.Generator, n: int, up: tuple[float, float],
          pong_every: int = 0, pong_leg: tuple[float, float] = (0.0002, 0.002)) -> list[tuple[float, float]]:
    """``n`` statuses at 1 kHz, each arriving after an uplink delay drawn from ``up`` (s); every
    ``pong_every``-th period a PING/PONG with each leg drawn from ``pong_leg``. Returns (true taken
    host time, estimate, best round trip then or nan) per status."""
    out = []
    for k in range(n):
        d = 5.0 + k * PERIOD_S  # driver time, s
        host_taken = d + OFFSET_S
        recv = host_taken + rng.uniform(*up)
        clock.on_status(recv, d)
        rtt = clock.round_trip_s
        out.append((host_taken, clock.taken_s(d, recv), np.nan if rtt is None else rtt))
        if pong_every and k % pong_every == 0:
            sent = host_taken + 0.0003
            there, back = rng.uniform(*pong_leg), rng.uniform(*pong_leg)
            clock.on_pong(sent, sent + there + back, sent + there - OFFSET_S)
    return out


def test_status_arrivals_alone_stamp_within_the_shortest_transport_delay() -> None:
    """Before any PONG: the bound (earliest arrival - driver time) makes every stamp lag by the
    shortest uplink delay of the window (0.1 ms here) instead of each frame's own (up to 3 ms)."""
    clock = DriverClock()
    assert clock.offset_s is None and clock.taken_s(1.0, 2.0) == 2.0  # nothing known: the arrival
    res = np.array(_feed(clock, np.random.default_rng(3), 600, (0.0001, 0.003)))
    lag = res[100:, 1] - res[100:, 0]
    assert not clock.synchronized and clock.downlink_s() == 0.0
    assert np.all(lag >= 0.0) and np.all(lag <= 0.00011)  # the window's shortest delay: 0.1-0.11 ms


def test_pongs_stamp_each_reading_within_half_the_best_round_trip() -> None:
    """With PONGs (legs 0.2-2 ms each, asymmetric by chance) the error of a stamp is at most half
    the best round trip's asymmetry (< best round trip / 2), and a stamp is never after its arrival."""
    clock = DriverClock()
    rng = np.random.default_rng(5)
    res = np.array(_feed(clock, rng, 3000, (0.0002, 0.004), pong_every=20))
    assert clock.synchronized
    rtt = clock.round_trip_s
    assert rtt is not None and 0.0004 <= rtt < 0.0012
    assert clock.downlink_s() == pytest.approx(0.5 * rtt)
    err = res[200:, 1] - res[200:, 0]
    assert np.all(np.abs(err) <= 0.5 * res[200:, 2] + 1e-12)  # the best exchange of the window then
    # the estimate beats the arrival bound alone (its error is >= the 0.2 ms shortest uplink)
    assert np.median(np.abs(err)) < 0.0002


def test_a_jump_of_the_drivers_clock_drops_the_estimate() -> None:
    """The boards restarted (their clock starts again near 0): the first reading is stamped at its
    arrival (never MAX_LAG_S or more in the past), the estimate is rebuilt from the next ones."""
    clock = DriverClock()
    _feed(clock, np.random.default_rng(1), 100, (0.0002, 0.0005), pong_every=10)
    recv = 5.2 + OFFSET_S
    # a driver time of 0.05 s with the old offset would be 5 s before its arrival
    assert recv - (0.05 + OFFSET_S) > MAX_LAG_S
    assert clock.taken_s(0.05, recv) == recv and clock.jumps == 1 and clock.offset_s is None
    clock.on_status(recv, 0.05)
    clock.on_status(recv + 0.0012, 0.051)
    assert clock.taken_s(0.051, recv + 0.0012) == pytest.approx(recv + 0.001, abs=1e-12)


def test_bad_windows_are_refused() -> None:
    with pytest.raises(ParameterError, match="pong_window must be an integer >= 1, got 0"):
        DriverClock(pong_window=0)
    with pytest.raises(ParameterError, match="arrival_window"):
        DriverClock(arrival_window=True)  # type: ignore[arg-type]
    clock = DriverClock()
    clock.on_pong(1.0, 0.9, 0.95)  # a negative round trip (clock confusion) is ignored
    assert not clock.synchronized
