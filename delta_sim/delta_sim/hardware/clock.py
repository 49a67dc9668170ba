"""The drivers' clock on the host's: when was a STATUS taken? (pure, times injected).

A STATUS carries ``driver_time_us``, the boards' clock at the instant they sampled the encoders
and closed the period means. The bridge receives it later -- the frame's transmission, the
serial driver, the host scheduling the I/O thread: 0.1-1 ms on the emulated drivers here, with
a long tail on a loaded machine. A reading stamped when it *arrives* is therefore late by that
much, and differently late each time (at the circle's 0.157 m/s, 0.5 ms is 0.08 mm).

:class:`DriverClock` maps driver time (unwrapped, s) to host time (the bridge's monotonic
clock, s), ``host = driver + offset``, from two kinds of evidence:

* **PING/PONG** (:meth:`DriverClock.on_pong`): a PING leaves at ``t_send``, the boards stamp its
  PONG with their time ``d`` on arrival and answer at once, the PONG arrives at ``t_recv``; with
  equal delays both ways ``d`` happened at ``(t_send + t_recv) / 2``, within half the round trip
  whatever the delays. Of the last :data:`PONG_WINDOW` exchanges the one with the
  shortest round trip is kept (the one least delayed by the host: the NTP "minimum filter");
* **STATUS arrivals** (:meth:`DriverClock.on_status`): a reading cannot arrive before it was
  taken, so ``offset <= t_recv - d`` for each. The smallest ``t_recv - d`` of the last window
  of statuses is the offset plus the shortest transport delay: a bound on the PONG estimate
  (never a stamp after the arrival), and the estimate itself until a PONG came (stamps then lag
  by the shortest transport delay only, not by each frame's own).

The windows (:data:`PONG_WINDOW`, :data:`ARRIVAL_WINDOW`) make the estimate follow a slow drift
between the two crystals (tens of ppm: tens of microseconds per second), at the cost of the best
exchange of the window being up to a second or two old. :meth:`DriverClock.taken_s` is the host time of a reading;
:meth:`DriverClock.downlink_s` half the best round trip (how long a COMMAND takes to reach the
boards, for the controller's look-ahead).
"""

from __future__ import annotations

import math
from collections import deque

from delta_description.errors import ParameterError

#: PONG exchanges the offset is taken from (at the bridge's 20 Hz: the last 1.6 s).
PONG_WINDOW = 32
#: STATUS arrivals the bound is taken over (0.5-2 s at 1000-250 Hz).
ARRIVAL_WINDOW = 500
#: A reading that would have been taken longer than this before it arrived means the drivers'
#: clock jumped (they restarted): the estimate is dropped and rebuilt, s.
MAX_LAG_S = 1.0


class DriverClock:
    """Driver time -> host time (see the module docstring).

    Args:
        pong_window: PONG exchanges kept for the minimum filter.
        arrival_window: STATUS arrivals kept for the bound.

    Raises:
        ParameterError: a window < 1.
    """

    def __init__(self, pong_window: int = PONG_WINDOW, arrival_window: int = ARRIVAL_WINDOW) -> None:
        for name, n in (("pong_window", pong_window), ("arrival_window", arrival_window)):
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ParameterError(f"DriverClock {name} must be an integer >= 1, got {n!r}")
        self.window = arrival_window
        self._pongs: deque[tuple[float, float]] = deque(maxlen=pong_window)  # (round trip s, offset s)
        self._arrivals: deque[float] = deque(maxlen=arrival_window)  # t_recv - d, s
        #: times the estimate was dropped because the drivers' clock jumped
        self.jumps = 0
        self._best_pong: tuple[float, float] | None = None
        self._bound: float = math.inf

    def reset(self) -> None:
        """Forget everything (the drivers restarted: their clock starts again)."""
        self._pongs.clear()
        self._arrivals.clear()
        self._best_pong = None
        self._bound = math.inf

    @property
    def synchronized(self) -> bool:
        """A PONG came: the offset is known to within half the best round trip."""
        return self._best_pong is not None

    @property
    def offset_s(self) -> float | None:
        """``host - driver``, s: the PONG estimate, bounded by the arrivals (``None`` before any)."""
        bound = self._bound
        if self._best_pong is not None:
            return min(self._best_pong[1], bound)
        return bound if math.isfinite(bound) else None

    @property
    def round_trip_s(self) -> float | None:
        """The best PING -> PONG round trip of the window, s (``None`` before the first)."""
        return None if self._best_pong is None else self._best_pong[0]

    def downlink_s(self) -> float:
        """How long a frame takes from the host to the boards, s: half the best round trip (0
        before the first PONG)."""
        rtt = self.round_trip_s
        return 0.0 if rtt is None else 0.5 * rtt

    def on_pong(self, sent_s: float, received_s: float, driver_s: float) -> None:
        """A PONG: its PING left at ``sent_s``, it came back at ``received_s`` (host, s); the boards
        stamped it ``driver_s`` (driver time, unwrapped, s). A negative round trip is ignored."""
        rtt = received_s - sent_s
        if not rtt >= 0.0:
            return
        self._pongs.append((rtt, 0.5 * (sent_s + received_s) - driver_s))
        self._best_pong = min(self._pongs)

    def on_status(self, received_s: float, driver_s: float) -> None:
        """A STATUS stamped ``driver_s`` (driver time, s) arrived at ``received_s`` (host, s)."""
        lag = received_s - driver_s
        full = len(self._arrivals) == self.window
        oldest = self._arrivals[0] if full else math.inf
        self._arrivals.append(lag)
        if lag <= self._bound:
            self._bound = lag
        elif oldest <= self._bound:  # the minimum just left the window
            self._bound = min(self._arrivals)

    def taken_s(self, driver_s: float, received_s: float) -> float:
        """Host time (s) at which a reading stamped ``driver_s`` (driver time, s) that arrived at
        ``received_s`` was taken: never after its arrival (``received_s`` while nothing is known)."""
        off = self.offset_s
        if off is None:
            return received_s
        taken = driver_s + off
        if received_s - taken > MAX_LAG_S:  # the drivers' clock jumped (a restart): start again
            self.reset()
            self.jumps += 1
            return received_s
        return min(taken, received_s)


__all__ = ["ARRIVAL_WINDOW", "MAX_LAG_S", "PONG_WINDOW", "DriverClock"]
