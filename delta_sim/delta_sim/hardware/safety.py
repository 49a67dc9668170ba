"""The bridge's safety supervisor: may commands reach the joints now? (pure, time injected).

Fed every STATUS and CONFIG_ACK with the time it arrived (``now``, s, the bridge's monotonic
clock) and asked with the time of the question, it decides:

* **stale status**: the newest STATUS is older than ``status_timeout_s`` -> no commands (the
  drivers' own watchdog takes over after ``driver_watchdog_s``); :meth:`SafetySupervisor.poll`
  reports the change each way once, for the log;
* **encoder mismatch**: the back-EMF speed and the encoder's speed (both from
  :class:`~delta_sim.hardware.estimator.Estimate`) are compared through a first-order filter of
  time constant :data:`MISMATCH_FILTER_S`, ``m_k = m_{k-1} + a (w_emf - w_enc - m_{k-1})`` with
  ``a = h / (MISMATCH_FILTER_S + h)``, over consecutive statuses only (an interval above
  :data:`CONSECUTIVE_FACTOR` status periods means statuses were lost or the drivers were silent:
  the counts' difference then spans the gap while the period means cover the last period only),
  and not the period after such a gap either (the back-EMF's ``L di/dt`` differences two period
  means: along a run of periods those terms telescope to one bounded residue, set against a mean
  over a gap they do not);
  beyond ``encoder_mismatch_rad_s`` while the drivers drive, it latches (a frozen or slipping
  encoder: the bridge disables the drivers). A joint whose encoder is frozen while it turns at
  ``w`` trips after ``k = floor(ln(1 - limit / w) / ln(1 - a)) + 2`` statuses (the first speed is not compared), about
  ``-MISMATCH_FILTER_S ln(1 - limit / w)``;
* **latched faults**: a motor fault flag (over-current, encoder error, driver fault) or the
  FAULTED state once the drivers were seen enabled, a driver reboot (a CONFIG_ACK with a new
  ``boot_id`` after referencing: the counts were lost) and a refused configuration. A latch
  stays until :meth:`SafetySupervisor.clear` (a new referencing);
* **driver watchdog recovery**: the drivers tripped their watchdog (state WATCHDOG) while the
  link is healthy again: :meth:`SafetySupervisor.should_reenable` says when to send
  ENABLE(clear), at most every :data:`REENABLE_PERIOD_S`.

:meth:`SafetySupervisor.can_command` is the conjunction: referenced, port open, no latch, the
newest STATUS fresh and ENABLED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from delta_sim.hardware import protocol as P
from delta_sim.hardware.estimator import Estimate

FloatArray = NDArray[np.float64]

#: Time constant of the encoder/back-EMF mismatch filter, s.
MISMATCH_FILTER_S = 0.2
#: Shortest time between two ENABLE(clear) sent to recover from the drivers' watchdog, s.
REENABLE_PERIOD_S = 0.1
#: Statuses further apart than this many nominal periods are not compared for the encoder check.
CONSECUTIVE_FACTOR = 1.5
#: Driver states in which the motors are driven (the encoder check applies).
DRIVING_STATES = (P.DriverState.ENABLED, P.DriverState.WATCHDOG)
_LATCHED_BITS = int(P.MotorFlag.LATCHED)


@dataclass(frozen=True)
class Latch:
    """A fault that latched: what to report, and whether the bridge must disable the drivers."""

    text: str
    disable: bool


def check_config_ack(ack: P.ConfigAck, requested: P.Config, expected_boot_id: int = 0) -> str | None:
    """Why the drivers' answer to our CONFIG rules out commanding them (``None``: it does not):
    the configuration refused, another protocol version, or -- with ``expected_boot_id`` != 0 --
    another boot id (the drivers restarted since they were homed)."""
    if ack.result != 0:
        return f"the drivers refused the configuration {requested}: {'; '.join(requested.problems()) or 'no reason'}"
    if ack.protocol_version != P.PROTOCOL_VERSION:
        return f"the drivers speak protocol version {ack.protocol_version}, the bridge {P.PROTOCOL_VERSION}"
    if expected_boot_id and ack.boot_id != expected_boot_id:
        return (f"the drivers report boot id {ack.boot_id:08x}, expected {expected_boot_id:08x}: they restarted "
                "(encoder counts lost) or this is another board")
    return None


def motor_faults(st: P.Status) -> list[str]:
    """``"joint j: flag, flag"`` for every motor of ``st`` with latched fault flags."""
    out = []
    for j, m in enumerate(st.motors):
        bits = m.flags & _LATCHED_BITS  # plain ints: this runs at every STATUS
        if bits:
            out.append(f"joint {j + 1}: {', '.join(P.flag_names(bits, P.MotorFlag))}")
    return out


class SafetySupervisor:
    """See the module docstring.

    Args:
        status_timeout_s: a STATUS older than this is stale, s.
        encoder_mismatch_rad_s: the filtered |back-EMF speed - encoder speed| that latches, rad/s.
        status_period_s: the drivers' nominal status period, s.
        filter_s: the mismatch filter's time constant, s.
    """

    def __init__(self, status_timeout_s: float, encoder_mismatch_rad_s: float, status_period_s: float = 0.002,
                 filter_s: float = MISMATCH_FILTER_S) -> None:
        self.status_timeout_s = float(status_timeout_s)
        self.status_period_s = float(status_period_s)
        self.encoder_mismatch_rad_s = float(encoder_mismatch_rad_s)
        self.filter_s = float(filter_s)
        #: the port is open
        self.connected = False
        #: the joints are referenced (commands may flow)
        self.referenced = False
        #: the latched fault, or ``None``
        self.latched: str | None = None
        #: the newest STATUS and when it arrived (s)
        self.status: P.Status | None = None
        self.status_time_s: float | None = None
        #: boot id of the drivers as first seen (or as seen at the last :meth:`clear`)
        self.boot_id: int | None = None
        #: boot id of the newest CONFIG_ACK
        self.reported_boot_id: int | None = None
        #: filtered back-EMF minus encoder speed per joint, rad/s
        self.mismatch_rad_s: FloatArray = np.zeros(3)
        self._armed = False  # an ENABLED status was seen since clear(): motor faults latch
        self._consecutive = False  # the previous STATUS followed its predecessor by about a period
        self._stale_reported = False
        self._last_enable_s = -math.inf

    # ----- inputs ---------------------------------------------------------------------------------
    def link_up(self) -> None:
        self.connected = True

    def link_down(self) -> None:
        self.connected = False

    def clear(self) -> None:
        """Forget latched faults: a new referencing starts (not referenced until it succeeds;
        motor faults latch again once the drivers are seen enabled; the mismatch filter restarts
        at zero). The drivers' boot id becomes the one they reported last: the next referencing
        homes on their present counts."""
        self.boot_id = self.reported_boot_id
        self.latched = None
        self.mismatch_rad_s = np.zeros(3)
        self._armed = False
        self.referenced = False

    def on_config_ack(self, ack: P.ConfigAck, refused_config: str = "") -> Latch | None:
        """A CONFIG_ACK: a refused configuration latches; a new boot id after referencing latches.

        Args:
            refused_config: how to name the configuration in the report.
        """
        latch: Latch | None = None
        if ack.result != 0:
            latch = Latch(f"the drivers refused the configuration {refused_config}".rstrip(), disable=False)
        elif self.referenced and self.boot_id is not None and ack.boot_id != self.boot_id:
            latch = Latch(f"the drivers restarted (boot id {self.boot_id:08x} -> {ack.boot_id:08x}): encoder "
                          "references lost; restart the bridge to home again", disable=False)
        self.reported_boot_id = ack.boot_id
        if self.boot_id is None or not self.referenced:
            self.boot_id = ack.boot_id
        return self._latch(latch)

    def on_status(self, now: float, st: P.Status, est: Estimate) -> Latch | None:
        """A STATUS arrived at ``now`` (s); returns the fault it latched, if any."""
        self.status, self.status_time_s = st, now
        if st.state == P.DriverState.ENABLED:
            self._armed = True
        latch: Latch | None = None
        faults = motor_faults(st)
        if self._armed and (faults or st.state == P.DriverState.FAULTED):
            latch = Latch("driver fault: " + ("; ".join(faults) or "state FAULTED"), disable=False)
        raw, emf, h = est.raw_velocity_rad_s, est.emf_velocity_rad_s, est.interval_s
        consecutive = 0.0 < h <= CONSECUTIVE_FACTOR * self.status_period_s
        # the back-EMF's inductance term differences this period's mean current with the previous
        # period's: compared only when that one was a period too, so the term telescopes along a run
        follows, self._consecutive = self._consecutive, consecutive and raw is not None
        if raw is not None and emf is not None and consecutive and follows:
            a = h / (self.filter_s + h)
            self.mismatch_rad_s = self.mismatch_rad_s + a * ((emf - raw) - self.mismatch_rad_s)
            bad = np.abs(self.mismatch_rad_s) > self.encoder_mismatch_rad_s
            if latch is None and bad.any() and st.state in DRIVING_STATES:
                j = int(np.argmax(np.abs(self.mismatch_rad_s)))
                latch = Latch(f"encoder mismatch on joint {j + 1}: back-EMF says {emf[j]:.2f} rad/s, the encoder "
                              f"{float(est.sample.velocity_rad_s[j]):.2f} rad/s (frozen or slipping encoder): "
                              "drivers disabled", disable=True)
        return self._latch(latch)

    def _latch(self, latch: Latch | None) -> Latch | None:
        if latch is None or self.latched is not None:
            return None
        self.latched = latch.text
        return latch

    def enable_sent(self, now: float) -> None:
        """An ENABLE went out at ``now`` (s)."""
        self._last_enable_s = now

    # ----- questions ------------------------------------------------------------------------------
    def status_age_s(self, now: float) -> float:
        """Age of the newest STATUS at ``now``, s (inf before the first)."""
        return now - self.status_time_s if self.status_time_s is not None else math.inf

    def stale(self, now: float) -> bool:
        return self.status_age_s(now) > self.status_timeout_s

    def driver_state(self) -> int | None:
        return self.status.state if self.status is not None else None

    def can_command(self, now: float) -> bool:
        """Commands sent at ``now`` would reach the joints: referenced, port open, no latch, the
        newest STATUS fresh and ENABLED."""
        return (self.referenced and self.connected and self.latched is None
                and self.driver_state() == P.DriverState.ENABLED and not self.stale(now))

    def should_reenable(self, now: float) -> bool:
        """The drivers tripped their watchdog and everything else is healthy: send ENABLE(clear)
        (at most every :data:`REENABLE_PERIOD_S`)."""
        return (self.driver_state() == P.DriverState.WATCHDOG and self.connected and self.latched is None
                and self.referenced and not self.stale(now) and now - self._last_enable_s >= REENABLE_PERIOD_S)

    def poll(self, now: float) -> Literal["stale", "fresh"] | None:
        """Report the status stream going stale (while connected and referenced) and coming back,
        once each."""
        stale = self.stale(now)
        if stale and not self._stale_reported and self.connected and self.referenced:
            self._stale_reported = True
            return "stale"
        if not stale and self._stale_reported:
            self._stale_reported = False
            return "fresh"
        return None


__all__ = ["CONSECUTIVE_FACTOR", "DRIVING_STATES", "MISMATCH_FILTER_S", "REENABLE_PERIOD_S", "Latch",
           "SafetySupervisor", "check_config_ack", "motor_faults"]
