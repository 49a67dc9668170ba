"""The fastest pick-and-place cycle in ``delta report`` (part of section 5, issue 13).

Runs the ``pick-place`` scenario (two there-and-back cycles, 0.1 s dwells) at its fixed timing and
at the time-optimal one (``fastest``, margin 0.85) with computed torque and MPC on
``thesis_delta``, and the margin sweep under model error (an unmodelled 0.5 kg payload on the
plant, the controller's masses 20 % heavy; one cycle). The markdown sits between
:data:`BEGIN` and :data:`END`, so ``delta report --section fastest`` regenerates it alone in an
existing report.
"""

from __future__ import annotations

import time
from typing import Any

from delta_control.scenarios import ScenarioResult, run_scenario
from delta_control.trajectory.time_optimal import DEFAULT_TORQUE_MARGIN

BEGIN = "<!-- section:fastest: regenerate alone with `delta report --section fastest` -->"
END = "<!-- /section:fastest -->"
#: Margins of the model-error sweep: the plan told the 0.5 kg payload, and the plan of the nominal robot.
MARGINS_KNOWN = (0.87, 0.9, 0.95)
MARGINS_NOMINAL = (0.67, 0.75, 0.85)
#: The model-error target: tracking RMS over the motion, m.
MODEL_ERROR_TARGET_M = 0.2e-3
CONTROLLER_LABEL = {"ctc": "computed torque", "mpc": "MPC"}


def run_fastest(short: bool = False, log: Any = print) -> dict[str, Any]:
    """Every run of the section (``short``: one cycle instead of two for the nominal rows)."""
    runs: dict[tuple[Any, ...], ScenarioResult] = {}

    feedback: dict[tuple[Any, ...], float] = {}

    def run(key: tuple[Any, ...], **kw: Any) -> None:
        t0 = time.perf_counter()
        r = runs[key] = run_scenario("pick-place", key[0], **kw)
        known = kw.get("payload_kg", 0.0) if kw.get("plan_knows_payload", True) else 0.0
        feedback[key] = feedback_torque(r, known)
        log(f"  pick-place {' '.join(str(k) for k in key):<28} {time.perf_counter() - t0:6.1f} s")

    for ctrl in ("ctc", "mpc"):
        run((ctrl, "fixed"), short=short)
        run((ctrl, "fastest"), short=short, fastest=True)
    error = {"payload_kg": 0.5, "model_error": 0.2, "short": True, "fastest": True}
    for margin in MARGINS_KNOWN:
        run(("ctc", "known", margin), torque_margin=margin, **error)
    for margin in MARGINS_NOMINAL:
        run(("ctc", "nominal", margin), torque_margin=margin, plan_knows_payload=False, **error)
    known_ok = [m for m in MARGINS_KNOWN
                if runs[("ctc", "known", m)].metrics["rms_error_m"] <= MODEL_ERROR_TARGET_M]
    chosen = max(known_ok) if known_ok else min(MARGINS_KNOWN)
    run(("mpc", "known", chosen), torque_margin=chosen, **error)
    return {"runs": runs, "short": short, "chosen": chosen, "feedback": feedback,
            "holding": holding_torques(runs[("ctc", "known", MARGINS_KNOWN[0])], 0.5)}


def holding_torques(result: ScenarioResult, payload_kg: float) -> dict[str, float]:
    """The largest torque that holds the robot still anywhere on the run's path, N m, without and
    with ``payload_kg``; the friction allowance of the plan; the torque limit."""
    import numpy as np

    from delta_description import load_robot
    from delta_sim.dynamics import DeltaDynamics

    robot = load_robot(result.robot)
    q = result.log.reference.joint_position[::10]
    lim, fr = robot.limits, robot.friction
    return {"nominal": float(np.max(np.abs(DeltaDynamics(robot).gravity_torque(q)))),
            "payload": float(np.max(np.abs(DeltaDynamics(robot.with_payload(payload_kg)).gravity_torque(q)))),
            "friction": fr.viscous_nm_s_per_rad * lim.joint_speed_max_rad_s + fr.coulomb_nm,
            "limit": lim.torque_limit_nm}


def feedback_torque(result: ScenarioResult, plan_payload_kg: float) -> float:
    """Largest ``|applied torque - the plan's torque|`` over the run, N m: what the feedback added on
    top of the rigid inverse dynamics the plan was made with (of the robot with ``plan_payload_kg``)."""
    import numpy as np

    from delta_control.trajectory.feasibility import inverse_dynamics_batch
    from delta_description import load_robot
    from delta_sim.dynamics import DeltaDynamics

    robot = load_robot(result.robot)
    dyn = DeltaDynamics(robot.with_payload(robot.inertia.payload_mass + plan_payload_kg))
    ref = result.log.reference
    tau = inverse_dynamics_batch(dyn, ref.joint_position, ref.joint_velocity, ref.joint_acceleration)
    return float(np.max(np.abs(result.log.command - tau)))


def _f(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v) * scale:.{digits}g}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(out + ["| " + " | ".join(r) + " |" for r in rows])


def section(data: dict[str, Any]) -> str:
    """The markdown of the subsection (between the markers)."""
    runs: dict[tuple[Any, ...], ScenarioResult] = data["runs"]
    md = [BEGIN, "### The fastest cycle (issue 13)\n"]
    fast = runs[("ctc", "fastest")]
    traj: Any = fast.setup.trajectory
    cycles = 1 if data["short"] else 2
    md.append(
        f"The same path re-timed time-optimally (`delta run pick-place --fastest`): TOPP-RA (`toppra`) under the "
        f"joint speed, joint acceleration, tool speed and torque limits, the torque through the nominal rigid inverse "
        f"dynamics at {DEFAULT_TORQUE_MARGIN:g} of the 5 N m limit minus the worst friction, each leg's profile then "
        f"smoothed by a {1e3 * 0.01:g} ms moving average (continuous acceleration; +10 ms per leg), the 0.1 s dwells "
        f"kept; {cycles} there-and-back cycle{'s' if cycles > 1 else ''}. Legs: TOPP-RA "
        + ", ".join(f"{v:.3f}" for v in traj.topp_moves) + " s (fixed timing: 0.9 s each). The MPC predicts at every "
        "control period for this reference (`stride` 1; at its default 5 ms it tracked at 0.16 mm RMS). Cycle time = "
        "when the tool is within 0.02 mm of the end point after the reference stops; TOPP-RA time = the raw "
        "TOPP-RA legs plus the dwells between them.\n")
    rows = []
    for timing in ("fixed", "fastest"):
        for ctrl in ("ctc", "mpc"):
            r = runs[(ctrl, timing)]
            m, c = r.metrics, r.metrics["cycle"]
            ref = c.get("topp_cycle_s", c["planned_cycle_s"])
            per_cycle = (c["arrival_s"] or float("nan")) / cycles
            rows.append([timing, CONTROLLER_LABEL[ctrl], _f(ref, digits=4), _f(c["arrival_s"], digits=4),
                         _f(c["cycle_time_ratio"], digits=4), f"{60.0 / per_cycle:.1f}", _f(m["rms_error_m"], 1e3),
                         _f(m["max_error_m"], 1e3), _f(c["max_dwell_start_error_m"], 1e3), _f(m["peak_torque_nm"]),
                         _f(100 * m["saturated_fraction"])])
    md.append(_table(["timing", "controller", "TOPP-RA / planned cycle [s]", "cycle time [s]", "ratio",
                      "cycles/min (with dwells)", "RMS error [mm]", "max error [mm]", "max error at dwell start [mm]",
                      "peak torque [N m]", "time saturated %"], rows) + "\n")
    rows = []
    for ctrl in ("ctc", "mpc"):
        m = runs[(ctrl, "fastest")].metrics
        c = m["cycle"]
        ok = (m["rms_error_m"] <= 0.1e-3 and c["max_dwell_start_error_m"] <= 0.02e-3
              and m["saturated_fraction"] == 0.0 and c["cycle_time_ratio"] is not None
              and c["cycle_time_ratio"] <= 1.05)
        rows.append([f"fastest pick-place, {CONTROLLER_LABEL[ctrl]}",
                     f"RMS {_f(m['rms_error_m'], 1e3)} mm, dwell start {_f(c['max_dwell_start_error_m'], 1e3)} mm, "
                     f"torque clipped {_f(100 * m['saturated_fraction'])} % of the time, cycle "
                     f"{_f(c['cycle_time_ratio'], digits=4)} x TOPP-RA",
                     "RMS <= 0.1 mm, <= 0.02 mm at dwell start, no clipping, <= 1.05 x", "yes" if ok else "NO"])
    md.append(_table(["target", "measured", "required", "met"], rows) + "\n")
    fb = data["feedback"]
    hold = data["holding"]
    floor_nom = (hold["nominal"] + hold["friction"]) / hold["limit"]
    floor_pay = (hold["payload"] + hold["friction"]) / hold["limit"]
    md.append("**With model error** (`--payload 0.5 --model-error 0.2`: 0.5 kg on the plant that the controller's "
              "model does not have, its masses 20 % heavy; one cycle). The payload raises the torque that merely "
              f"holds the robot at the place point from {hold['nominal']:.3g} to {hold['payload']:.3g} N m (of "
              f"{hold['limit']:g}), so what matters is what the plan knows:\n")
    rows = []
    for kind, margins in (("known", MARGINS_KNOWN), ("nominal", MARGINS_NOMINAL)):
        for margin in margins:
            r = runs[("ctc", kind, margin)]
            m, c = r.metrics, r.metrics["cycle"]
            rows.append(["payload known" if kind == "known" else "nominal robot", CONTROLLER_LABEL["ctc"],
                         f"{margin:g}",
                         _f(c["topp_cycle_s"], digits=4), _f(m["rms_error_m"], 1e3), _f(m["max_error_m"], 1e3),
                         _f(c["max_dwell_start_error_m"], 1e3), _f(100 * m["saturated_fraction"]),
                         _f(fb[("ctc", kind, margin)])])
    chosen = data["chosen"]
    r = runs[("mpc", "known", chosen)]
    m, c = r.metrics, r.metrics["cycle"]
    rows.append(["payload known", CONTROLLER_LABEL["mpc"], f"{chosen:g}", _f(c["topp_cycle_s"], digits=4),
                 _f(m["rms_error_m"], 1e3), _f(m["max_error_m"], 1e3), _f(c["max_dwell_start_error_m"], 1e3),
                 _f(100 * m["saturated_fraction"]), _f(fb[("mpc", "known", chosen)])])
    md.append(_table(["plan made for", "controller", "torque margin", "TOPP-RA cycle [s]", "RMS error [mm]",
                      "max error [mm]", "max error at dwell start [mm]", "time saturated %",
                      "feedback on top of the plan [N m]"], rows) + "\n")
    known = {mg: runs[("ctc", "known", mg)].metrics["rms_error_m"] for mg in MARGINS_KNOWN}
    nominal = {mg: runs[("ctc", "nominal", mg)].metrics["rms_error_m"] for mg in MARGINS_NOMINAL}
    ok = [mg for mg, e in known.items() if e <= MODEL_ERROR_TARGET_M]
    verdict = (f"a margin of {max(ok):g} keeps the tracking error at {_f(known[max(ok)], 1e3)} mm RMS (<= 0.2 mm)"
               if ok else "no margin tried keeps the RMS error <= 0.2 mm")
    worst_known = min(MARGINS_NOMINAL)
    md.append(f"* Plan told the payload (as a robot is given its load data): {verdict}; RMS at "
              + ", ".join(f"{mg:g}: {_f(e, 1e3)} mm" for mg, e in known.items())
              + f". Below {floor_pay:.3f} the plan refuses the path: holding the place point alone needs "
              f"{hold['payload']:.3g} N m, more than the margin leaves after the friction. The price is time: "
              "near the place point the bound barely exceeds the holding torque, so the legs crawl there (the "
              "cycle is slower than at the fixed timing).\n"
              "* Plan made for the nominal robot (the payload unknown to it too): the real torque exceeds the plan by "
              f"the payload's share (~{100 * (hold['payload'] / hold['nominal'] - 1):.0f} % at rest), the loop "
              "saturates; RMS at "
              + ", ".join(f"{mg:g}: {_f(e, 1e3)} mm" for mg, e in nominal.items())
              + f". The lowest margin tried, {worst_known:g}, just above the {floor_nom:.3f} below which the nominal "
              f"robot's own holding torque ({hold['nominal']:.3g} N m) no longer fits, comes closest: a plan that does "
              "not know the load cannot be made safe by the margin alone.\n")
    fb_nom = max(fb[("ctc", "fastest")], fb[("mpc", "fastest")])
    md.append(f"* Why 0.85 by default: on the robot as modelled the feedback adds at most {_f(fb[('ctc', 'fastest')])} "
              f"N m (computed torque) and {_f(fb[('mpc', 'fastest')])} N m (MPC) to the plan's torque, "
              f"{_f(100 * fb_nom / 5.0)} % of the limit; the 15 % left (0.75 N m) is {_f(0.75 / fb_nom, digits=2)} "
              "times that, and about what the 20 %-heavy model with the unmodelled payload needed at 0.87 "
              f"({_f(fb[('ctc', 'known', MARGINS_KNOWN[0])])} N m, no clipping); it needed "
              + ", ".join(f"{_f(fb[('ctc', 'known', mg)])} N m at {mg:g}" for mg in MARGINS_KNOWN[1:])
              + ", and clipped.\n")
    md.append(END)
    return "\n".join(md) + "\n"


def replace_section(markdown: str, new_section: str) -> str:
    """``markdown`` with the fastest subsection replaced by ``new_section`` (or inserted before
    section 6, when it has none yet)."""
    from delta_control.report import replace_marked_section

    return replace_marked_section(markdown, new_section, BEGIN, END, "\n## 6.")


__all__ = ["BEGIN", "END", "replace_section", "run_fastest", "section"]
