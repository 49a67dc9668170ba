"""What the live view knows of the run, ROS-free (times as arguments, ns): the newest measured joint
angles, the measured and desired tool paths of the last ``trail_s`` of robot time, and the current goal.

* measured: :meth:`ViewState.measured` with each joint state the view draws (the newest at each
  frame); its tool position (forward kinematics) joins the measured trail when its stamp is new;
* desired: :meth:`ViewState.desired` with each ``/delta/cartesian_setpoint`` message's samples
  (stamp, position); a chunk re-sent from an earlier stamp replaces what followed it, as in the
  controller's buffer; the trail shows the samples up to the newest measured stamp (set-points run
  ahead of the robot);
* goal: from the trajectory node's verdicts on ``/delta/motion_status``: ``accepted #n: target [x, y,
  z] m ...`` makes that point the current goal, any other accepted request (a named motion, a stop)
  clears it, a rejected one changes nothing (the robot keeps its course).
"""

from __future__ import annotations

import re
from collections import deque

import numpy as np

from delta_bringup_scripts.view.figure import FloatArray, kinematics_of
from delta_description import Robot
from delta_description.errors import DeltaError, InputError

#: The goal in an accepted target's status (``accepted #3: target [0.05, 0.05, -0.7] m in 1.2 s, ...``).
_TARGET_RE = re.compile(r"^accepted #\d+: target \[([^\]]+)\]")


class ViewState:
    """See the module docstring.

    Args:
        robot: the robot drawn (forward kinematics of the measured angles).
        trail_s: robot time the trails cover, s.
        max_points: most points kept per trail (older ones are dropped first).
    """

    def __init__(self, robot: Robot, trail_s: float = 10.0, max_points: int = 2000) -> None:
        if not (trail_s > 0.0 and np.isfinite(trail_s)):
            raise InputError(f"trail_s must be a positive number of seconds, got {trail_s!r}")
        if max_points < 2:
            raise InputError(f"max_points must be >= 2, got {max_points}")
        self.robot = robot
        self.kin = kinematics_of(robot)
        self.trail_ns = round(trail_s * 1e9)
        self._measured: deque[tuple[int, FloatArray]] = deque(maxlen=max_points)
        self._desired: deque[tuple[int, FloatArray]] = deque(maxlen=max_points)
        self.theta: FloatArray | None = None
        self.stamp_ns = -1
        self.goal: FloatArray | None = None

    # ----- inputs -------------------------------------------------------------------------------
    def measured(self, theta: FloatArray, stamp_ns: int) -> None:
        """A measured joint state (rad) stamped ``stamp_ns``. One without a forward solution is kept
        for nothing (the previous pose stays drawn)."""
        try:
            tool = self.kin.forward(theta)
        except DeltaError:
            return
        self.theta = np.asarray(theta, dtype=np.float64)
        if stamp_ns < self.stamp_ns:  # time went back (a new run, or a replayed bag looping): start afresh
            self._measured.clear()
            self._desired.clear()
        if stamp_ns != self.stamp_ns:
            self._measured.append((stamp_ns, tool))
        self.stamp_ns = stamp_ns

    def desired(self, stamps_ns: list[int], points: FloatArray) -> None:
        """Desired tool positions (m) at ``stamps_ns`` (increasing), one set-point message's samples."""
        if not stamps_ns:
            return
        first = stamps_ns[0]
        while self._desired and self._desired[-1][0] >= first:
            self._desired.pop()
        step = max(1, len(stamps_ns) // 10)  # ~10 samples per message are plenty for a trail
        for i in range(0, len(stamps_ns), step):
            self._desired.append((stamps_ns[i], points[i]))

    def status(self, text: str) -> None:
        """A ``/delta/motion_status`` line."""
        if not text.startswith("accepted"):
            return
        m = _TARGET_RE.search(text)
        self.goal = None
        if m is not None:
            try:
                g = np.array([float(v) for v in m.group(1).split(",")])
            except ValueError:
                return
            if g.shape == (3,) and np.isfinite(g).all():
                self.goal = g

    # ----- outputs ------------------------------------------------------------------------------
    def trails(self) -> tuple[FloatArray | None, FloatArray | None]:
        """(desired, measured) tool paths of the last ``trail_s`` up to the newest measured stamp."""
        now = self.stamp_ns
        lo = now - self.trail_ns
        m = [p for t, p in self._measured if lo <= t <= now]
        d = [p for t, p in self._desired if lo <= t <= now]
        return (np.stack(d) if len(d) >= 2 else None), (np.stack(m) if len(m) >= 2 else None)


def thin(points: FloatArray | None, most: int) -> FloatArray | None:
    """Every k-th row of a trail ``points`` (``None`` stays ``None``) so that at most ``most`` remain, the
    newest row always kept (the live view's and a bag's scene draw at most this many points a line)."""
    if points is None or len(points) <= most:
        return points
    k = -(-len(points) // most)
    out: FloatArray = points[::-1][::k][::-1]
    return out

