"""``delta bench motion``: the fastest 25/305/25 mm pick-and-place cycle per robot and payload.

The path is the suite's :class:`~delta_control.trajectory.cartesian.PickPlaceCycle` (25 mm up,
305 mm across, 25 mm down and back, the corners rounded by overlapping the moves: ~12 mm), one
there-and-back cycle without dwell, from the scenario's pick point (152.5 mm to the -x side of
the 20 deg pose). It is re-timed by :func:`~delta_control.trajectory.time_optimal.time_optimal`
with the payload *known* to the plan (the dynamics of ``robot.with_payload(kg)``), at the torque
margin given (default 0.85; a payload whose holding torque alone exceeds that margin is refused,
and the row re-planned at 0.95 and marked). Printed per robot and payload:

* TOPP-RA time: the two legs as TOPP-RA times them (the raw bang-bang profile), s;
* cycle: the executed reference, i.e. with the 10 ms smoothing of each leg, s, and picks/min
  (one pick per there-and-back cycle, as industrial figures count, dwells not included);
* the limits the profile rides (those within 1 % of their bound somewhere);
* planning time: wall time of ``time_optimal`` (the first call also imports toppra, which
  imports matplotlib: reported apart), s;
* for comparison with the issue's estimate (0.387 s per leg, 5 N m, 4 rad/s, lumped model),
  the raw TOPP-RA cycle under the torque (at the full limit) and joint speed limits alone.

Wall-clock numbers on a shared machine: run it twice.
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from dataclasses import replace

import numpy as np

#: When a payload makes the path infeasible at the margin asked for (holding it alone needs more),
#: the row is re-planned at this margin and marked.
FALLBACK_MARGIN = 0.95


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="delta bench motion", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", default="thesis_delta,compact_delta", help="comma-separated robots")
    parser.add_argument("--payloads", default="0,0.1,0.5", help="comma-separated payloads, kg")
    parser.add_argument("--torque-margin", type=float, default=0.85, help="fraction of the torque limit (0.85)")
    args = parser.parse_args(argv)

    from delta_control.trajectory.base import sample_trajectory
    from delta_control.trajectory.cartesian import PickPlaceCycle
    from delta_control.trajectory.feasibility import inverse_dynamics_batch
    from delta_control.trajectory.time_optimal import TimeOptimalSettings, time_optimal
    from delta_description import load_robot
    from delta_description.errors import DeltaError
    from delta_kinematics import DeltaKinematics
    from delta_sim.dynamics import DeltaDynamics

    t0 = time.perf_counter()
    import toppra  # noqa: F401  (its import cost, apart)

    import_s = time.perf_counter() - t0
    print(f"motion benchmark: the fastest 25/305/25 mm cycle (PickPlaceCycle, no dwell), torque margin "
          f"{args.torque_margin:g}, python {platform.python_version()}, {platform.machine()}; toppra import "
          f"{import_s:.2f} s")
    print(f"{'robot':<14} {'payload':>7} {'TOPP-RA legs [s]':>17} {'TOPP-RA':>8} {'cycle':>7} {'picks/min':>9} "
          f"{'plan [s]':>8} {'binding limits':<34} {'torque+speed only':>17}")
    for name in args.robots.split(","):
        base = load_robot(name.strip())
        kin = DeltaKinematics.from_robot(base)
        pick = np.asarray(kin.forward(np.full(3, math.radians(20.0)))) + np.array([-0.1525, 0.0, 0.0])
        cycle = PickPlaceCycle(pick, cycles=1, dwell_s=0.0)
        for kg in (float(v) for v in args.payloads.split(",")):
            robot = base.with_payload(base.inertia.payload_mass + kg)
            dyn = DeltaDynamics(robot)
            margin = args.torque_margin
            while True:
                t1 = time.perf_counter()
                try:
                    fast = time_optimal(cycle, robot, kin, dyn, TimeOptimalSettings(torque_margin=margin))
                    break
                except DeltaError as exc:
                    print(f"{robot.name:<14} {kg:>7.2f} refused at margin {margin:g}: {exc}")
                    if margin >= FALLBACK_MARGIN:
                        fast = None
                        break
                    margin = FALLBACK_MARGIN
            if fast is None:
                continue
            plan_s = time.perf_counter() - t1
            legs = fast.topp_moves
            s = sample_trajectory(fast, kin, np.arange(0.0, fast.duration, 2.5e-4))
            lim, fr = robot.limits, robot.friction
            tau = np.abs(inverse_dynamics_batch(dyn, s.joint_position, s.joint_velocity, s.joint_acceleration))
            f_max = fr.viscous_nm_s_per_rad * lim.joint_speed_max_rad_s + fr.coulomb_nm
            use = {"torque": (float(tau.max()) + f_max) / (margin * lim.torque_limit_nm),
                   "joint speed": float(np.abs(s.joint_velocity).max()) / lim.joint_speed_max_rad_s,
                   "joint accel": float(np.abs(s.joint_acceleration).max()) / lim.joint_acceleration_max_rad_s2,
                   "tool speed": float(np.linalg.norm(s.cartesian_velocity, axis=1).max())
                   / lim.cartesian_speed_max_m_s}
            binding = ", ".join(k for k, v in use.items() if v >= 0.99) or "-"
            loose = replace(robot, limits=replace(lim, cartesian_speed_max_m_s=1e3,
                                                  joint_acceleration_max_rad_s2=1e6))
            only = time_optimal(cycle, loose, kin, dyn, TimeOptimalSettings(torque_margin=1.0, smoothing_s=0.0))
            note = "" if margin == args.torque_margin else f"  (at margin {margin:g})"
            print(f"{robot.name:<14} {kg:>7.2f} {' + '.join(f'{v:.3f}' for v in legs):>17} {sum(legs):>8.3f} "
                  f"{fast.duration:>7.3f} {60.0 / fast.duration:>9.1f} {plan_s:>8.2f} {binding:<34} "
                  f"{only.topp_s:>17.3f}{note}")
    return 0


__all__ = ["main"]
