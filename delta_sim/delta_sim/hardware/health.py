"""The bridge's health report (``/diagnostics``), built from its parts (pure, time injected).

:func:`build_health` puts the link, the safety supervisor and the counters into one
:class:`~delta_sim.backend.BackendHealth`: the worst condition decides level and message (port
lost, stale status, a latched fault, driver fault, driver watchdog, not referenced, drivers not
enabled, recent bad frames, in that order); the values carry every counter. Two small meters
feed it: :class:`LinkErrorWindow` (bad frames over the last ~2 s) and :class:`RateMeter`
(statuses per second).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from delta_sim.backend import BackendHealth
from delta_sim.hardware import protocol as P
from delta_sim.hardware.safety import SafetySupervisor, motor_faults

#: Bad frames are reported if any were dropped within about this window, s.
LINK_ERROR_WINDOW_S = 2.0
#: The window advances in steps of this, s.
LINK_ERROR_STEP_S = 0.25


class LinkErrorWindow:
    """Bad frames dropped recently: the running total sampled every :data:`LINK_ERROR_STEP_S`,
    kept for :data:`LINK_ERROR_WINDOW_S`."""

    def __init__(self) -> None:
        self._hist: deque[tuple[float, int]] = deque()

    def update(self, now: float, total: int) -> None:
        """Record the running total of bad frames ``total`` at ``now`` (s); call often."""
        hist = self._hist
        if not hist or now - hist[-1][0] >= LINK_ERROR_STEP_S:
            hist.append((now, total))
            while len(hist) > 2 and now - hist[0][0] > LINK_ERROR_WINDOW_S:
                hist.popleft()

    def recent(self, now: float, total: int) -> tuple[int, float]:
        """(bad frames since the oldest sample, seconds that covers) at ``now``."""
        if not self._hist:
            return 0, 0.0
        t0, n0 = self._hist[0]
        return total - n0, now - t0


class RateMeter:
    """Events per second over the last ``window_s`` (arrival times kept in a bounded deque)."""

    def __init__(self, window_s: float = 1.0, maxlen: int = 4000) -> None:
        self.window_s = float(window_s)
        self._times: deque[float] = deque(maxlen=maxlen)

    def add(self, now: float) -> None:
        self._times.append(now)

    def rate(self, now: float) -> float:
        n = sum(1 for t in self._times if now - t <= self.window_s)
        return n / self.window_s


@dataclass(frozen=True)
class Counters:
    """The bridge's counters, for the report."""

    commands_sent: int
    commands_suppressed: int
    reconnects: int
    status_rate_hz: float
    rtt_s: Sequence[float]
    #: running mean of (arrival - taken) of the readings, s
    reading_age_s: float = 0.0
    #: the best recent PING round trip, s (``None`` before the first PONG)
    ping_rtt_best_s: float | None = None
    #: statuses superseded by a newer one read at once (not answered)
    superseded: int = 0


def _state_name(st: P.Status | None) -> str:
    return P.DriverState(st.state).name if st is not None else "unknown"


def build_health(now: float, port: str, ever_connected: bool, supervisor: SafetySupervisor, holding: bool,
                 offset_rad: NDArray[np.float64], parser: P.FrameParser, seq_filter: P.SequenceFilter,
                 errors: LinkErrorWindow, counters: Counters) -> BackendHealth:
    """The health report at ``now`` (s) (module docstring)."""
    sv = supervisor
    st = sv.status
    age = sv.status_age_s(now)
    state = _state_name(st)
    faults = motor_faults(st) if st is not None else []
    level, msg = 0, "running"
    if not sv.connected:
        level, msg = 2, (f"serial device {port} lost: reconnecting" if ever_connected
                         else f"serial device {port} not open yet: connecting")
    elif age > sv.status_timeout_s:
        level, msg = 2, (f"no status from the drivers for {age * 1e3:.0f} ms: not commanding" if math.isfinite(age)
                         else "no status from the drivers yet: not commanding")
    elif sv.latched is not None:
        level, msg = 2, sv.latched
    elif st is not None and st.state == P.DriverState.FAULTED:
        level, msg = 2, "driver fault: " + ("; ".join(faults) or "unknown")
    elif st is not None and st.state == P.DriverState.WATCHDOG:
        level, msg = 1, "driver watchdog tripped: drivers hold; re-enabling"
    elif not sv.referenced:
        level, msg = 1, "joints not referenced (homing)"
    elif st is not None and st.state != P.DriverState.ENABLED:
        level, msg = 1, f"drivers {state.lower()}"
    dropped = parser.stats.dropped + seq_filter.out_of_order + seq_filter.duplicates
    recent, span = errors.recent(now, dropped)
    if level == 0 and recent > 0:
        level, msg = 1, f"link errors: {recent} bad frames dropped in the last {span:.1f} s"
    rtt = sorted(counters.rtt_s)
    ps = parser.stats
    values = (
        ("port", port), ("connected", str(sv.connected)), ("driver_state", state),
        ("driver_flags", ",".join(P.flag_names(st.flags, P.GlobalFlag)) if st is not None else ""),
        ("motor_faults", "; ".join(faults)), ("referenced", str(sv.referenced)),
        ("bridge_holding", str(holding)), ("latched", sv.latched or ""),
        ("boot_id", f"{sv.boot_id:08x}" if sv.boot_id is not None else ""),
        ("offset_rad", str(np.round(offset_rad, 6).tolist())),
        ("status_rate_hz", f"{counters.status_rate_hz:.0f}"),
        ("status_age_ms", f"{age * 1e3:.1f}" if math.isfinite(age) else "inf"),
        ("rtt_p50_ms", f"{rtt[len(rtt) // 2] * 1e3:.2f}" if rtt else "nan"),
        ("reading_age_ms", f"{counters.reading_age_s * 1e3:.3f}"),
        ("ping_rtt_best_ms", "nan" if counters.ping_rtt_best_s is None else f"{counters.ping_rtt_best_s * 1e3:.3f}"),
        ("frames_ok", str(ps.frames)), ("frames_dropped", str(ps.dropped)), ("crc_errors", str(ps.crc_errors)),
        ("cobs_errors", str(ps.cobs_errors)), ("short_frames", str(ps.short)), ("oversized", str(ps.oversized)),
        ("out_of_order", str(seq_filter.out_of_order)), ("duplicates", str(seq_filter.duplicates)),
        ("frames_lost", str(seq_filter.gaps)), ("driver_rx_errors", str(st.rx_errors if st else 0)),
        ("encoder_mismatch_rad_s", str(np.round(sv.mismatch_rad_s, 4).tolist())),
        ("commands_sent", str(counters.commands_sent)), ("commands_suppressed", str(counters.commands_suppressed)),
        ("reconnects", str(counters.reconnects)), ("statuses_superseded", str(counters.superseded)),
    )
    return BackendHealth(level, msg, values, sv.can_command(now))


__all__ = ["LINK_ERROR_STEP_S", "LINK_ERROR_WINDOW_S", "Counters", "LinkErrorWindow", "RateMeter", "build_health"]
