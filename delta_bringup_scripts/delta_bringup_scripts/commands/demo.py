"""``delta demo``: the main job, as a user would run it.

1. Kinematics: IK/FK of a few points, a round trip over random poses, the workspace plot.
2. The simulated robot: ``delta sim --record`` (every node a process, lockstep, the run
   recorded to a bag), then ``delta target`` to a few points, ``delta circle`` (the thesis
   circle), each printing its error, then Ctrl-C (SIGINT) to stop the suite.
3. ``delta analyze`` of the bag: the metrics and the paths of the plots.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from delta_bringup_scripts.commands._common import add_robot_argument, robot_from_args

HELP = "the main job: kinematics, then the simulated robot over DDS (targets, circle), recorded and analysed"

DEMO_TARGETS = ((0.05, 0.05, -0.7), (-0.1, 0.08, -0.75), (0.0, -0.12, -0.65))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument("--out", default="build/demo", metavar="DIR",
                        help="where the plot, the bag and the figures go (default build/demo)")
    parser.add_argument("--kinematics-only", action="store_true", help="only part 1 (no ROS)")
    parser.add_argument("--controller", default="ctc", choices=("pid", "pdg", "ctc", "mpc"),
                        help="controller of the simulated robot (default ctc)")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    kinematics_demo(args, out / "workspace.png")
    if args.kinematics_only:
        return 0
    return simulation_demo(args, out)


def kinematics_demo(args: argparse.Namespace, plot_path: Path) -> None:
    import numpy as np

    from delta_description.errors import UnreachableError
    from delta_kinematics import DeltaKinematics
    from delta_kinematics.workspace import plot_workspace

    robot = robot_from_args(args)
    kin = DeltaKinematics.from_robot(robot)
    home = kin.forward([0.5, 0.5, 0.5])
    print(f"robot: {robot.name}")
    print(f"home (theta = 0.5 rad each): tool at ({home[0]:.4f}, {home[1]:.4f}, {home[2]:.4f}) m")
    reach = robot.geometry.upper_arm_length + robot.geometry.forearm_length
    points = [home, home + [0.1, 0.0, 0.0], home + [-0.05, 0.08, -0.1], home + [0.0, -0.12, 0.05],
              home + [0.0, 0.0, -2.0 * reach]]
    for p in points:
        tag = f"({p[0]: .4f}, {p[1]: .4f}, {p[2]: .4f}) m"
        try:
            theta = kin.inverse(p)
        except UnreachableError as exc:
            print(f"IK {tag}: unreachable, as expected -> {exc}")
            continue
        deg = ", ".join(f"{math.degrees(t):.3f}" for t in theta)
        back = kin.forward(theta)
        print(f"IK {tag}: theta = ({deg}) deg; FK back: error {np.linalg.norm(back - p):.2e} m; "
              f"margin {float(kin.singularity_margin(theta)):.3f}")
    rng = np.random.default_rng(20261212)
    lim = robot.limits
    theta = rng.uniform(lim.joint_min_rad, lim.joint_max_rad, size=(100_000, 3))
    err = np.abs(kin.inverse(kin.forward(theta)) - theta).max()
    print(f"round trip IK(FK(theta)) over 100000 random poses in the joint limits: max error {err:.2e} rad")
    vol = plot_workspace(kin, plot_path, samples=100_000, title=robot.name)
    print(f"workspace volume: {vol.volume_m3:.4f} m^3 +/- {vol.stderr_m3:.1g} m^3")
    print(f"workspace plot: {plot_path.resolve()}")


def simulation_demo(args: argparse.Namespace, out: Path) -> int:
    """Part 2 and 3, through the real commands (each a process, as in two terminals)."""
    import os
    import time

    from delta_bringup_scripts.cli_process import DeltaProcess, run_delta
    from delta_bringup_scripts.ros_env import allocate_domain_id, ros_environment

    runs = out / "runs"
    robot_args = [] if args.robot is None else ["--robot", args.robot]
    with allocate_domain_id() as lease:  # a domain of its own: never drives someone else's robot
        env = ros_environment(domain_id=lease.domain_id)
        print(f"\n$ delta sim --controller {args.controller} --record {runs}   (ROS_DOMAIN_ID={lease.domain_id})",
              flush=True)

        def show(line: str) -> None:
            if line.startswith(("delta sim", "  ")):
                print("  | " + line, flush=True)

        sim = DeltaProcess(["sim", "--controller", args.controller, "--record", str(runs), *robot_args], env, show)
        code = 0
        try:
            if sim.wait_for("Ctrl-C to stop", 120.0) is None:
                print("delta demo: the simulated robot did not come up:\n" + sim.tail(30))
                return 1
            steps = [["target", *[str(c) for c in p]] for p in DEMO_TARGETS] + [["circle"], ["home"]]
            for step in steps:
                print(f"\n$ delta {' '.join(step)}", flush=True)
                t0 = time.monotonic()
                res = run_delta([*step, *(robot_args if step[0] == "target" else [])], env, 600.0)
                for line in (res.stdout + res.stderr).splitlines():
                    print("  " + line)
                print(f"  ({time.monotonic() - t0:.1f} s, exit code {res.returncode})", flush=True)
                code = code or res.returncode
        finally:
            print("\n$ Ctrl-C (SIGINT to delta sim)", flush=True)
            sim.stop(timeout_s=60.0)
    bags = sorted(p for p in runs.glob("delta_*") if p.is_dir())
    if not bags:
        print("delta demo: no bag was written")
        return 1
    bag = bags[-1]
    print(f"\n$ delta analyze {bag} --plot {out / 'plots'} --json {out / 'analysis.json'}", flush=True)
    res = run_delta(["analyze", str(bag), "--plot", str(out / "plots"), "--json", str(out / "analysis.json")],
                    os.environ, 600.0)
    print(res.stdout + res.stderr, end="")
    print(f"\nbag: {bag.resolve()} (open the .mcap in any MCAP viewer; `delta replay {bag}` republishes it)")
    return code or res.returncode
