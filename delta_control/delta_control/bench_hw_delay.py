"""``delta bench hw-delay``: what the hardware loop's delay costs, in scripted time (printed numbers).

The thesis circle closed through the emulated driver boards' own firmware
(:class:`delta_sim.hardware.firmware.DriverFirmware`: the state machine, the period means of duty
and current, encoder counts; motor-mode :class:`delta_sim.DeltaPlant` behind it), the bridge's
:class:`~delta_sim.hardware.estimator.StatusEstimator` and the in-loop
:class:`~delta_control.loop.ControlLoop` (computed torque, motor actuation: what ``delta hw``
runs), with no threads and no wall clock: each STATUS is taken at its period, and the command
computed from it lands ``delay + U(0, jitter)`` later. So the tracking error is split into what
the mechanism costs (delay 0: encoder quantization, period means, the control law) and what each
millisecond of delay and jitter adds, with and without the delay compensation of ``delta hw``
(:meth:`delta_sim.stepping.SerialEventStepper.on_sample`; here the loop is told ``delay +
jitter / 2``, the expected landing, as the live loop knows the mean but not each frame's share).
The error is the *true* one: forward kinematics of the emulated robot's joint angles at each
STATUS against the desired tool position at that instant (no stamps involved). Deterministic
(seeded jitter).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from delta_description.errors import ParameterError

#: Set-points go to the loop in chunks of this many samples, this far ahead (the realtime stream's
#: defaults: the loop's buffer holds 2000 samples, not a whole circle at 1 kHz).
SETPOINT_CHUNK = 50
SETPOINT_LEAD_S = 0.2
#: How often the host stalls in ``delta bench hw-delay --stall-ms`` (not a multiple of the periods), s.
STALL_PERIOD_S = 0.37
#: The fraction of the boards' polls that come late in ``delta bench hw-delay --board-late-ms``.
BOARD_LATE_FRACTION = 0.3


@dataclass(frozen=True)
class DelayRun:
    """One closed-loop run: its settings and the true tool error (m) at each STATUS."""

    rate_hz: float
    delay_s: float
    jitter_s: float
    compensate: bool
    error_m: np.ndarray
    fault: str

    def summary(self) -> str:
        e = self.error_m * 1e3
        head = (f"{self.rate_hz:6g} Hz  delay {self.delay_s * 1e3:4.2f} ms  jitter {self.jitter_s * 1e3:4.2f} ms  "
                f"{'compensated' if self.compensate else 'plain      '}")
        if self.fault:
            return f"{head}  FAULT: {self.fault}"
        return (f"{head}  RMS {np.sqrt(np.mean(e**2)):8.4f}  median {np.median(e):8.4f}  max {e.max():8.4f} mm"
                f"  ({e.size} statuses)")


def run_delayed_circle(rate_hz: float, delay_s: float, jitter_s: float = 0.0, compensate: bool = True,
                       seed: int = 0, short: bool = True, stamp_mode: str = "taken", stall_s: float = 0.0,
                       stall_period_s: float = 0.5, board_late_s: float = 0.0) -> DelayRun:
    """The thesis circle on the emulated firmware at ``rate_hz`` with commands landing ``delay_s +
    U(0, jitter_s)`` after their STATUS (module docstring).

    ``stamp_mode`` "taken" (the bridge's default: the loop gets the reading's own time and, with
    ``compensate``, a look-ahead of its age when handled + ``delay_s + jitter_s / 2``) or "arrival"
    (the reading stamped when handled, no look-ahead: the bridge before the driver clock). With
    ``stall_s`` > 0 the host stalls for that long every ``stall_period_s`` (a loaded machine): the
    readings taken meanwhile are handled at the stall's end, at once (as the bridge does, only the
    newest answered). The bridge's safety checks
    (:class:`~delta_sim.hardware.safety.SafetySupervisor`: the encoder/back-EMF check) run on
    every reading; a latch is reported as a fault. With ``board_late_s`` > 0 the emulated boards'
    process is scheduled late (a starved emulator): a seeded :data:`BOARD_LATE_FRACTION` of the
    polls come ``U(0, board_late_s)`` after the STATUS was due, and the boards send what was due
    then (:meth:`~delta_sim.hardware.firmware.DriverFirmware.poll`).

    Raises:
        ParameterError: a rate outside 50..2000 Hz, a negative or non-finite delay or jitter.
    """
    from delta_control.loop import make_control_loop
    from delta_control.scenarios import SCENARIOS
    from delta_control.trajectory import plan
    from delta_description import load_robot
    from delta_kinematics import DeltaKinematics
    from delta_sim.dynamics import DeltaDynamics
    from delta_sim.hardware import protocol as P
    from delta_sim.hardware.actuation import supply_voltage, volts_to_duty
    from delta_sim.hardware.config import SerialConfig
    from delta_sim.hardware.estimator import StatusEstimator
    from delta_sim.hardware.firmware import DriverFirmware
    from delta_sim.hardware.safety import SafetySupervisor
    from delta_sim.motor import DCMotor
    from delta_sim.plant import DeltaPlant

    if not (math.isfinite(stall_period_s) and stall_period_s > stall_s):
        raise ParameterError(f"stall_period_s must be longer than stall_s = {stall_s!r} s, got {stall_period_s!r}")
    if not (math.isfinite(rate_hz) and 50.0 <= rate_hz <= 2000.0):
        raise ParameterError(f"rate must be 50..2000 Hz (the drivers' status periods), got {rate_hz!r}")
    if stamp_mode not in ("taken", "arrival"):
        raise ParameterError(f"stamp_mode must be 'taken' or 'arrival', got {stamp_mode!r}")
    for name, v in (("delay_s", delay_s), ("jitter_s", jitter_s), ("stall_s", stall_s),
                    ("board_late_s", board_late_s)):
        if not (math.isfinite(v) and v >= 0.0):
            raise ParameterError(f"{name} must be finite and >= 0 s, got {v!r}")
    robot = load_robot("thesis_delta")
    kin = DeltaKinematics.from_robot(robot)
    setup = SCENARIOS["thesis-circle"].build(robot, kin, short)
    q0 = [float(x) for x in setup.initial_theta]
    cfg = SerialConfig(port="scripted", rate_hz=rate_hz, offset_rad=(q0[0], q0[1], q0[2]),
                       counts_per_rev=(float(robot.actuator.encoder_counts_per_rev),) * 3,
                       gear_ratio=(float(robot.actuator.gear_ratio),) * 3, homing="none")
    period = cfg.status_period_s
    samples, _ = plan(setup.trajectory, robot, kin, period, dynamics=DeltaDynamics(robot),
                      duration_s=setup.trajectory.duration)
    plant = DeltaPlant(robot, mode="motor", encoder_quantization=False)
    plant.reset(np.asarray(setup.initial_theta, dtype=np.float64))
    fw = DriverFirmware(plant, 0.0)
    motor = DCMotor.from_actuator(robot.actuator)
    est = StatusEstimator(cfg, motor)
    loop = make_control_loop({"robot": "thesis_delta", "controller": "ctc", "model_error": 0.0, "actuation": "motor",
                              "rate_hz": rate_hz, "initial_position_rad": list(setup.initial_theta),
                              "setpoint_timeout_s": 600.0})
    stamps = np.round((samples.t - samples.t[0]) * 1e9).astype(np.int64)
    chunks = [slice(i, min(i + SETPOINT_CHUNK, stamps.size)) for i in range(0, stamps.size, SETPOINT_CHUNK)]
    parser = P.FrameParser()
    seq = 1
    for start in (cfg.driver_config(), P.Enable(0b111, clear_faults=True)):
        fw.receive(P.encode_frame(start, seq), 0.0)
        seq += 1
    rng = np.random.default_rng(seed)
    supervisor = SafetySupervisor(cfg.status_timeout_s, cfg.encoder_mismatch_rad_s, period)
    pending: list[tuple[float, bytes]] = []  # (landing time s, frame), in landing order
    inbox: list[tuple[float, float, P.Status]] = []  # (time the host handles it, taken, STATUS)
    t, t_end = 0.0, float(samples.t[-1] - samples.t[0])
    times: list[float] = []
    thetas: list[np.ndarray] = []
    latch = ""
    late_rng = np.random.default_rng(seed + 1)
    next_poll = 0.0
    while t <= t_end:
        while chunks and stamps[chunks[0].start] * 1e-9 <= t + SETPOINT_LEAD_S:  # sent ahead, as the live stream
            c = chunks.pop(0)
            loop.add_setpoint(int(stamps[c.start]), stamps[c] - stamps[c.start], samples.joint_position[c],
                              samples.joint_velocity[c], samples.joint_acceleration[c], t)
        while pending and pending[0][0] <= t:
            fw.receive(pending.pop(0)[1], t)
        out = b""
        if t >= next_poll:  # the boards' process runs (late, with board_late_s)
            out = fw.poll(t)
            late = board_late_s > 0.0 and late_rng.uniform() < BOARD_LATE_FRACTION
            next_poll = fw.next_status_s + (late_rng.uniform(0.0, board_late_s) if late else 0.0)
        for _, msg in parser.feed(out):
            if isinstance(msg, P.Status):
                times.append(t)
                thetas.append(np.array(plant.true_joints[0]))
                k = int(t / stall_period_s) if stall_s > 0.0 else -1
                held = stall_s > 0.0 and k > 0 and t < k * stall_period_s + stall_s  # the host is stalled
                taken = msg.driver_time_us * 1e-6  # the boards' clock starts at 0 here: when it was taken
                inbox.append((k * stall_period_s + stall_s if held else t, taken, msg))
        batch = []  # the readings handled now: as the bridge, answer only the newest
        while inbox and inbox[0][0] <= t:
            batch.append(inbox.pop(0))
        for k, (_, taken, msg) in enumerate(batch):
            e = est.update(msg)
            found = supervisor.on_status(t, msg, e)
            if found is not None and not latch:
                latch = found.text
            if k < len(batch) - 1:
                continue
            age = t - taken
            # the age counts up to one period, as in SerialEventStepper (a reading handled later was held up)
            stamp, ahead = (t, 0.0) if stamp_mode == "arrival" else (taken, min(age, period) + delay_s + 0.5 * jitter_s)
            res = loop.step(round(stamp * 1e9), e.sample, t, ahead if compensate else 0.0)
            if res is not None:
                duty = volts_to_duty(res[0], est.direction, supply_voltage(msg, motor))
                pending.append((t + delay_s + rng.uniform(0.0, jitter_s), P.encode_frame(P.Command.duty(duty), seq)))
                pending.sort(key=lambda p: p[0])
                seq += 1
        if fw.state != P.DriverState.ENABLED:
            break
        t = min([max(next_poll, fw.next_status_s), *(p[0] for p in pending[:1]), *(m[0] for m in inbox[:1])])
    last_event = fw.events[-1] if fw.events else ""
    fault = "" if fw.state == P.DriverState.ENABLED else f"drivers {fw.state.name}: {last_event}"
    if latch:
        fault = f"{fault}; the bridge's check latched: {latch}" if fault else f"the bridge's check latched: {latch}"
    tt = np.array(times)
    desired = np.stack([np.interp(tt, samples.t - samples.t[0], samples.cartesian_position[:, i]) for i in range(3)],
                       axis=1)
    tool = kin.forward(np.array(thetas), strict=False)
    return DelayRun(rate_hz, delay_s, jitter_s, compensate, np.linalg.norm(tool - desired, axis=1), fault)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="delta bench hw-delay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", type=float, nargs="+", default=[250.0, 1000.0], metavar="HZ")
    parser.add_argument("--delays-ms", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5], metavar="MS")
    parser.add_argument("--jitter-ms", type=float, default=0.5, metavar="MS",
                        help="the landing time's spread, U(0, jitter) (default 0.5)")
    parser.add_argument("--stall-ms", type=float, default=0.0, metavar="MS",
                        help="the host stalls this long every 0.37 s (default 0: never); adds a row with the "
                             "readings stamped on arrival (the bridge before its driver clock)")
    parser.add_argument("--board-late-ms", type=float, default=0.0, metavar="MS",
                        help=f"the emulated boards' process runs up to this late for {BOARD_LATE_FRACTION:.0%} of "
                             "their statuses, seeded (default 0: on time)")
    parser.add_argument("--full", action="store_true", help="the whole circle (default: the short one)")
    args = parser.parse_args(argv)
    stall = args.stall_ms * 1e-3
    print("delta bench hw-delay: thesis circle, ctc in the loop, motor actuation, emulated firmware, scripted "
          "time; true tool error at each STATUS")
    if stall > 0.0:
        print(f"  the host stalls {args.stall_ms:g} ms every {STALL_PERIOD_S:g} s")
    if args.board_late_ms > 0.0:
        print(f"  the boards' process runs up to {args.board_late_ms:g} ms late for {BOARD_LATE_FRACTION:.0%} of "
              "their statuses")
    for rate in args.rates:
        for d in args.delays_ms:
            variants = [("arrival", False)] if stall > 0.0 else []
            variants += [("taken", False)] + ([("taken", True)] if d > 0.0 or stall > 0.0 else [])
            for stamps, comp in variants:
                run = run_delayed_circle(rate, d * 1e-3, args.jitter_ms * 1e-3 if d > 0.0 else 0.0, comp,
                                         short=not args.full, stamp_mode=stamps, stall_s=stall,
                                         stall_period_s=STALL_PERIOD_S, board_late_s=args.board_late_ms * 1e-3)
                print(f"  {stamps:<7} " + run.summary(), flush=True)
    return 0


__all__ = ["BOARD_LATE_FRACTION", "SETPOINT_CHUNK", "SETPOINT_LEAD_S", "STALL_PERIOD_S", "DelayRun", "main",
           "run_delayed_circle"]
