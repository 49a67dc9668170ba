"""A recorded run turned into the arrays and metrics of :mod:`delta_control.metrics`, plus timing. ROS-free.

Alignment: every sample is keyed by its ``header.stamp`` (integer ns; simulated time in a
lockstep run, wall time in a realtime run). Row ``k`` of the log is the measured joint state
stamped ``t_k`` (``/delta/joint_states``), the joint set-point stamped ``t_k``
(``/delta/joint_setpoint``, point 0), the command stamped ``t_k`` (``/delta/joint_command``
N m, or ``/delta/motor_command`` V: the controller stamps its answer with the state it
answers), the Cartesian set-point (``/delta/cartesian_setpoint`` point 0) and the measured tool
position (``/delta/ee_position``) at ``t_k``. Only stamps where state, joint set-point and
command all exist become rows. Re-sent duplicates (same stamp) are counted and the first one
is used. This is exactly the data ``delta_control.runner`` logs per period, with one
difference: the bag holds what the robot *measured* (encoder-quantized angles, and the tool
position computed from them), the runner also logs the plant's true state. So the bag's log
puts the measured angles where :class:`~delta_control.runner.RunLog` has the true ones, and
:func:`measured_view` does the same to an in-process log: ``compute_metrics`` of both then
compares like with like (see ``docs/recording.md``).

Quantities the bag cannot hold are left out: MPC solve times, solver iterations and fallback
counts (controller internals, not published). ``saturated_fraction`` is reconstructed as the
share of periods with a command within 1e-6 of its limit (the controllers clip to the limit).

Real-time bags (``delta sim --mode realtime``, ``delta hw``): the plant stamps its own readings and
the set-points are sent ahead in chunks, so no set-point shares a stamp with a joint state; each
answered joint state then gets the set-point interpolated at its stamp from every point of every
set-point message (:func:`setpoint_timeline`), and likewise the Cartesian set-point.

Timing (wall clock, from the recorder's receive times): per topic message count, duplicates,
achieved rate and receive-period percentiles; the loop's real-time factor (simulated time per
wall second); latencies at equal stamps: joint set-point received -> command received, and
joint state received -> command received (the controller's reaction time plus transport).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from delta_bringup_scripts.bag.reader import Bag, read_bag
from delta_description.errors import InputError
from delta_description.robot import JOINT_NAMES

JOINT_STATES = "/delta/joint_states"
JOINT_SETPOINT = "/delta/joint_setpoint"
CARTESIAN_SETPOINT = "/delta/cartesian_setpoint"
JOINT_COMMAND = "/delta/joint_command"
MOTOR_COMMAND = "/delta/motor_command"
EE_POSITION = "/delta/ee_position"
NS = 1_000_000_000
#: Stamps above this (2001-09-09) are wall-clock times, below it simulated times.
WALL_CLOCK_NS = 10**18
#: Keys of ``compute_metrics`` that a bag cannot provide (controller internals).
NOT_RECORDED = ("solve_time_ms", "solver_iterations", "fallback_steps")


@dataclass
class Stream:
    """One topic's samples keyed by stamp: values, first receive time, duplicate count, and (set-point
    topics) every decoded message, for the real-time alignment (:func:`setpoint_timeline`)."""

    values: dict[int, Any] = field(default_factory=dict)
    received_ns: dict[int, int] = field(default_factory=dict)
    duplicates: int = 0
    decoded: list[Any] = field(default_factory=list)

    def add(self, stamp: int, value: Any, received: int) -> None:
        if stamp in self.values:
            self.duplicates += 1
            return
        self.values[stamp] = value
        self.received_ns[stamp] = received


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def _joint_order(names: list[str]) -> list[int]:
    try:
        return [names.index(n) for n in JOINT_NAMES]
    except ValueError:
        raise InputError(f"a recorded message names joints {names!r}, expected {list(JOINT_NAMES)}") from None


def _js_value(m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    idx = _joint_order(list(m.name))

    def pick(arr: Any) -> np.ndarray:
        a = np.asarray(arr, dtype=np.float64)
        return a[idx] if a.size == len(m.name) else np.full(3, math.nan)

    return pick(m.position), pick(m.velocity), pick(m.effort)


Triple = tuple[np.ndarray, np.ndarray, np.ndarray]


def _jt_point(p: Any, idx: list[int]) -> Triple:
    return (np.asarray(p.positions, dtype=np.float64)[idx], np.asarray(p.velocities, dtype=np.float64)[idx],
            np.asarray(p.accelerations, dtype=np.float64)[idx])


def _cart_point(p: Any) -> Triple:
    tr, v, a = p.transforms[0].translation, p.velocities[0].linear, p.accelerations[0].linear
    return np.array([tr.x, tr.y, tr.z]), np.array([v.x, v.y, v.z]), np.array([a.x, a.y, a.z])


def _jt_value(m: Any) -> Triple:
    return _jt_point(m.points[0], _joint_order(list(m.joint_names)))


def _cart_value(m: Any) -> Triple:
    return _cart_point(m.points[0])


def _ee_value(m: Any) -> np.ndarray:
    return np.array([m.point.x, m.point.y, m.point.z], dtype=np.float64)


_EXTRACT = {JOINT_STATES: _js_value, JOINT_COMMAND: _js_value, MOTOR_COMMAND: _js_value,
            JOINT_SETPOINT: _jt_value, CARTESIAN_SETPOINT: _cart_value, EE_POSITION: _ee_value}


def _points(m: Any, topic: str) -> list[tuple[int, Triple]]:
    """Every point of a set-point message at its own time (stamp + ``time_from_start``, ns)."""
    t0 = _stamp(m.header)
    idx = _joint_order(list(m.joint_names)) if topic == JOINT_SETPOINT else []
    return [(t0 + int(p.time_from_start.sec) * NS + int(p.time_from_start.nanosec),
             _jt_point(p, idx) if topic == JOINT_SETPOINT else _cart_point(p)) for p in m.points]


def point_map(stream: Stream, topic: str) -> dict[int, Triple]:
    """Every point of every set-point message of ``topic`` (its :class:`Stream`) by its own time
    (ns), a later message's point replacing an earlier one for the same time (a preview point is
    replaced by the sample it previews). Lockstep and real-time runs send chunks of samples."""
    pts: dict[int, Triple] = {}
    for m in stream.decoded:
        pts.update(_points(m, topic))
    return pts


def setpoint_timeline(stream: Stream, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`point_map` as arrays: times (N,) ns and (N, 9) position, velocity, acceleration side
    by side."""
    pts = point_map(stream, topic)
    times = np.array(sorted(pts), dtype=np.int64)
    if times.size == 0:
        return times, np.zeros((0, 9))
    return times, np.stack([np.concatenate(pts[int(t)]) for t in times])


def interpolate_at(times: np.ndarray, values: np.ndarray, at: np.ndarray, max_gap_ns: int) -> np.ndarray:
    """``values`` (N, k) sampled at sorted, distinct ``times`` (N,) linearly interpolated at ``at``
    (M,); NaN rows where ``at`` is outside them or its two neighbours are more than ``max_gap_ns``
    apart."""
    out = np.full((at.size, values.shape[1]), math.nan)
    if times.size < 2:
        return out
    hi = np.searchsorted(times, at)
    ok = (hi > 0) & (hi < times.size)
    hi_ok = hi[ok]
    lo = hi_ok - 1
    span = times[hi_ok] - times[lo]
    f = ((at[ok] - times[lo]) / span)[:, None]
    res = values[lo] + f * (values[hi_ok] - values[lo])
    res[span > max_gap_ns] = math.nan
    out[ok] = res
    return out


def streams(bag: Bag) -> dict[str, Stream]:
    """The control topics of ``bag`` keyed by stamp (see the module docstring)."""
    out: dict[str, Stream] = {t: Stream() for t in _EXTRACT}
    for msg in bag.messages:
        fn = _EXTRACT.get(msg.topic)
        if fn is None:
            continue
        m = bag.decode(msg)
        if msg.topic in (JOINT_SETPOINT, CARTESIAN_SETPOINT):
            if not m.points:
                continue
            out[msg.topic].decoded.append(m)
        out[msg.topic].add(_stamp(m.header), fn(m), msg.log_time_ns)
    return out


def run_config(bag: Bag) -> dict[str, Any]:
    """What the bag says about its run: the suite's parameters (``params`` custom data) or {}."""
    custom = bag.info.metadata.get("delta", {})
    text = custom.get("params")
    cfg: dict[str, Any] = {}
    if text:
        try:
            params = yaml.safe_load(text) or {}
        except yaml.YAMLError:
            params = {}
        for node, body in params.items():
            if isinstance(body, Mapping):
                cfg[node] = dict(body.get("ros__parameters", {}))
    return cfg


@dataclass
class BagLog:
    """A bag as a :class:`~delta_control.runner.RunLog` (``log``) plus what came with it."""

    log: Any
    stamps_ns: np.ndarray
    streams: dict[str, Stream]
    command_topic: str
    missing_steps: int
    cartesian_complete: bool


def bag_log(bag: Bag, *, output_limit: float | None = None, steps: int | None = None) -> BagLog:
    """The run of ``bag`` as a RunLog with the measured angles as ``theta_true`` (module docstring).

    Args:
        output_limit: the command's limit (N m or V) for ``saturated``; None: nothing saturated.
        steps: keep only the first ``steps`` rows (a scenario's length).

    Raises:
        InputError: the bag has no joint states, joint set-points or commands at common stamps.
    """
    from delta_control.runner import RunLog
    from delta_control.trajectory.base import TrajectorySamples

    st = streams(bag)
    cmd_topic = JOINT_COMMAND if st[JOINT_COMMAND].values else MOTOR_COMMAND
    js, sp, cmd = st[JOINT_STATES].values, st[JOINT_SETPOINT].values, st[cmd_topic].values
    cart_sp, ee = st[CARTESIAN_SETPOINT].values, st[EE_POSITION].values
    stamps = sorted(set(js) & set(sp) & set(cmd))
    answered = sorted(set(js) & set(cmd))
    if answered and len(stamps) < len(answered) // 2:
        # the set-points travel in chunks (several samples per message): take every point at its
        # own time; lockstep chunks lie on the control grid, so each answered stamp has its exact
        # sample
        sp_points = point_map(st[JOINT_SETPOINT], JOINT_SETPOINT)
        if sum(s in sp_points for s in answered) >= len(answered) // 2:
            sp, cart_sp = sp_points, point_map(st[CARTESIAN_SETPOINT], CARTESIAN_SETPOINT)
            stamps = [s for s in answered if s in sp]
        else:
            # real time: the plant stamps its own readings; the set-points (sent ahead, in chunks)
            # are interpolated at each reading's stamp
            sp = _interpolated_setpoints(st[JOINT_SETPOINT], JOINT_SETPOINT, answered)
            cart_sp = _interpolated_setpoints(st[CARTESIAN_SETPOINT], CARTESIAN_SETPOINT, answered)
            stamps = list(sp)
    if not stamps:
        counts = {t: len(st[t].values) for t in (JOINT_STATES, JOINT_SETPOINT, cmd_topic)}
        raise InputError(f"the bag has no stamp with a joint state, a joint set-point and a command "
                         f"(samples per topic: {counts}); was the suite running while it recorded?")
    if stamps and not steps and ee:
        stamps = _common_span(stamps, ee, cart_sp)
    if steps is not None:
        stamps = stamps[: int(steps)]
    n = len(stamps)
    t_ns = np.asarray(stamps, dtype=np.int64)
    dts = np.diff(t_ns)
    dt_ns = int(np.median(dts)) if dts.size else 0
    missing = int(np.sum(np.maximum(0, np.round(dts / dt_ns).astype(np.int64) - 1))) if dt_ns > 0 else 0
    q = np.stack([js[s][0] for s in stamps])
    qd = np.stack([js[s][1] for s in stamps])
    effort = np.stack([js[s][2] for s in stamps])
    u = np.stack([cmd[s][2] for s in stamps])
    ref_q, ref_qd, ref_qdd = (np.stack([sp[s][i] for s in stamps]) for i in range(3))
    cart_ok = all(s in cart_sp and s in ee for s in stamps)
    nan3 = np.full(3, math.nan)
    cp, cv, ca = (np.stack([cart_sp[s][i] if s in cart_sp else nan3 for s in stamps]) for i in range(3))
    x = np.stack([ee.get(s, nan3) for s in stamps])
    # Simulated (lockstep) time is kept as it is; wall-clock stamps (realtime) start at 0.
    t: np.ndarray = np.asarray((t_ns - t_ns[0]) * 1e-9 if t_ns[0] > WALL_CLOCK_NS else t_ns * 1e-9,
                               dtype=np.float64)
    ref = TrajectorySamples(t, ref_q, ref_qd, ref_qdd, cp, cv, ca)
    sat: Any = np.zeros((n, 3), dtype=bool) if output_limit is None else np.abs(u) >= output_limit - 1e-6
    kind = "torque" if cmd_topic == JOINT_COMMAND else "voltage"
    log = RunLog(t, ref, q, qd, q.copy(), x, u, effort, sat, np.zeros(n, dtype=bool), np.full(n, math.nan),
                 np.full(n, -1.0), np.full(n, math.nan), kind, dt_ns * 1e-9)
    return BagLog(log, t_ns, st, cmd_topic, missing, cart_ok)


def _common_span(stamps: list[int], *tables: dict[int, Any]) -> list[int]:
    """``stamps`` without the leading and trailing ones that some of ``tables`` lacks: the recorder
    subscribes to each topic in turn (and a stream can end a tick before another at shutdown), so a
    recording's first and last control periods may miss the tool position; a period missing in the
    middle is a lost message and stays (the Cartesian figures then say "not recorded")."""
    def complete(s: int) -> bool:
        return all(s in tab for tab in tables)

    lo, hi = 0, len(stamps)
    while lo < hi and not complete(stamps[lo]):
        lo += 1
    while hi > lo and not complete(stamps[hi - 1]):
        hi -= 1
    return stamps[lo:hi] if hi > lo else stamps


def _interpolated_setpoints(stream: Stream, topic: str, answered: list[int]) -> dict[int, Triple]:
    """The set-point of ``topic`` at each stamp of ``answered`` (in order) that lies within the
    stream, interpolated from every point of every message (:func:`setpoint_timeline`)."""
    times, pva = setpoint_timeline(stream, topic)
    if times.size < 2:
        return {}
    at = np.asarray(answered, dtype=np.int64)
    gap = int(1.5 * np.median(np.diff(times)))
    vals = interpolate_at(times, pva, at, gap)
    ok = np.isfinite(vals).all(axis=1)
    return {int(t): (row[0:3], row[3:6], row[6:9]) for t, row in zip(at[ok], vals[ok], strict=True)}


def measured_view(log: Any, kinematics: Any) -> Any:
    """An in-process :class:`~delta_control.runner.RunLog` seen as a bag sees it: measured angles
    (and the tool position of the measured angles) in place of the true state."""
    from delta_control.runner import RunLog

    cart = np.asarray(kinematics.forward(log.theta_measured, strict=False), dtype=np.float64).reshape(-1, 3)
    return RunLog(log.t, log.reference, log.theta_measured.copy(), np.full_like(log.theta_dot_true, math.nan),
                  log.theta_measured.copy(), cart, log.command, log.effort_nm, log.saturated, log.fallback,
                  log.solve_time_s, log.iterations, log.compute_time_s, log.kind, log.dt, list(log.notes))


def _stats_ms(values_ns: np.ndarray) -> dict[str, float] | None:
    if values_ns.size == 0:
        return None
    v = values_ns.astype(np.float64) * 1e-6
    return {"count": int(v.size), "mean": float(np.mean(v)), "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)), "max": float(np.max(v))}


def timing(bag: Bag, st: dict[str, Stream], stamps: np.ndarray, command_topic: str) -> dict[str, Any]:
    """Achieved rates, receive periods, duplicates and latencies (wall clock; see the module docstring)."""
    by_topic: dict[str, list[int]] = {}
    for m in bag.messages:
        by_topic.setdefault(m.topic, []).append(m.log_time_ns)
    topics: dict[str, Any] = {}
    for topic, times in sorted(by_topic.items()):
        arr = np.sort(np.asarray(times, dtype=np.int64))
        span = (arr[-1] - arr[0]) * 1e-9 if arr.size > 1 else 0.0
        entry: dict[str, Any] = {"count": int(arr.size),
                                 "rate_hz": float((arr.size - 1) / span) if span > 0 else None,
                                 "period_ms": _stats_ms(np.diff(arr))}
        if topic in st:
            entry["duplicates"] = st[topic].duplicates
        topics[topic] = entry
    out: dict[str, Any] = {"topics": topics}
    js, sp, cmd = st[JOINT_STATES], st[JOINT_SETPOINT], st[command_topic]
    common = [int(s) for s in stamps]
    if len(common) > 1:
        wall = (js.received_ns[common[-1]] - js.received_ns[common[0]]) * 1e-9
        sim = (common[-1] - common[0]) * 1e-9
        out["loop_rate_hz"] = float((len(common) - 1) / wall) if wall > 0 else None
        out["real_time_factor"] = float(sim / wall) if wall > 0 else None
    # (real time: the set-points at these stamps were interpolated, not received: no such latency)
    out["latency_setpoint_to_command_ms"] = _stats_ms(
        np.array([cmd.received_ns[s] - sp.received_ns[s] for s in common if s in sp.received_ns], dtype=np.int64))
    out["latency_state_to_command_ms"] = _stats_ms(
        np.array([cmd.received_ns[s] - js.received_ns[s] for s in common], dtype=np.int64))
    return out


@dataclass
class Analysis:
    """Result of :func:`analyze`: metrics (same keys as ``delta run``), timing, bag facts, the log."""

    metrics: dict[str, Any]
    timing: dict[str, Any]
    bag: dict[str, Any]
    config: dict[str, Any]
    log: Any
    window: tuple[float, float] | None

    def as_json(self) -> dict[str, Any]:
        return {"bag": self.bag, "config": self.config, "metrics": self.metrics, "timing": self.timing}


def analyze(path: Path | str, *, scenario: str | None = None, short: bool | None = None,
            robot: str | None = None) -> Analysis:
    """Metrics and timing of the bag at ``path`` (complete or truncated).

    The scenario (evaluation window, step to evaluate, run length) and the robot come from the
    suite parameters stored in the bag by ``delta sim --record``; ``scenario``/``short``/``robot``
    override them. Without a scenario the whole recording is evaluated and no step metrics are
    computed.
    """
    from delta_control.metrics import compute_metrics
    from delta_description import load_robot

    bag = read_bag(path)
    cfg = run_config(bag)
    traj = cfg.get("trajectory_node", {})
    plant = cfg.get("plant_node", {})
    scen = traj.get("scenario", "") if scenario is None else scenario
    is_short = bool(traj.get("scenario_short", False)) if short is None else short
    robot_name = robot or plant.get("robot") or traj.get("robot") or "thesis_delta"
    rob = load_robot(robot_name)
    has_motor = any(m.topic == MOTOR_COMMAND for m in bag.messages[:2000]) or plant.get("actuation") == "motor"
    limit = rob.actuator.supply_voltage_v if has_motor else rob.limits.torque_limit_nm
    window: tuple[float, float] | None = None
    step = None
    steps: int | None = None
    if scen:
        from delta_control.scenarios import SCENARIOS
        from delta_control.trajectory import plan
        from delta_kinematics import DeltaKinematics

        if scen not in SCENARIOS:
            raise InputError(f"unknown scenario {scen!r}; available: {sorted(SCENARIOS)}")
        kin = DeltaKinematics.from_robot(rob)
        setup = SCENARIOS[scen].build(rob, kin, is_short)
        rate = float(plant.get("rate_hz", traj.get("rate_hz", 1000.0)))
        samples, _ = plan(setup.trajectory, rob, kin, round(1e9 / rate) * 1e-9)
        steps = len(samples.t)
        window, step = setup.window, setup.step
    bl = bag_log(bag, output_limit=limit, steps=steps)
    log = bl.log
    if steps is not None and len(log.t) < steps:
        window = (window[0], min(window[1], float(log.t[-1]))) if window else None
    m = compute_metrics(log, window, step)
    for key in NOT_RECORDED:
        m.pop(key, None)
    if not bl.cartesian_complete:
        for key in ("rms_error_m", "max_error_m", "rms_error_xyz_m", "max_error_xyz_m"):
            m[key] = None
    info = bag.info
    facts = {"path": str(info.path), "complete": info.complete, "truncation": info.truncation,
             "message_count": info.message_count, "duration_s": info.duration_s,
             "topics": {t.name: {"type": t.type_name, "count": t.count} for t in info.topics.values()},
             "rows": len(log.t), "first_stamp_ns": int(bl.stamps_ns[0]), "last_stamp_ns": int(bl.stamps_ns[-1]),
             "missing_steps": bl.missing_steps, "command_topic": bl.command_topic,
             "signals": "measured (joint_states, ee_position), not the plant's true state"}
    config = {"scenario": scen or None, "short": is_short if scen else None, "robot": robot_name,
              "controller": cfg.get("controller_node", {}).get("controller"),
              "time_mode": plant.get("time_mode"), "actuation": "motor" if has_motor else "torque",
              "scenario_steps": steps}
    return Analysis(m, timing(bag, bl.streams, bl.stamps_ns, bl.command_topic), facts, config, log, window)


def write_plots(result: Analysis, directory: Path, stem: str) -> list[Path]:
    """The ``delta run`` figures (joint error, command, Cartesian path/error) and a timing figure, PNG."""
    from delta_control.plots import plot_cartesian, plot_joint_error, plot_torque
    from delta_description import load_robot

    directory.mkdir(parents=True, exist_ok=True)
    log = result.log
    rob = load_robot(result.config["robot"])
    limit = rob.limits.torque_limit_nm if log.kind == "torque" else rob.actuator.supply_voltage_v
    paths = [plot_joint_error(log, directory / f"{stem}_joint_error.png", f"{stem}: joint error (measured)"),
             plot_torque(log, directory / f"{stem}_command.png", limit, f"{stem}: command"),
             plot_cartesian(log, directory / f"{stem}_cartesian.png", result.window, f"{stem}: tool (measured)")]
    paths.append(_plot_timing(result, directory / f"{stem}_timing.png", stem))
    return paths


def _plot_timing(result: Analysis, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 3.8))
    st = result.timing
    topics = [t for t, v in st["topics"].items() if v.get("rate_hz")]
    ax0.barh(topics, [st["topics"][t]["rate_hz"] for t in topics])
    ax0.set_xlabel("achieved rate [Hz] (receive times)")
    ax0.tick_params(axis="y", labelsize=7)
    ax0.grid(True, alpha=0.3)
    log = result.log
    ax1.set_title("latency percentiles [ms]")
    labels, p50, p99 = [], [], []
    for key, name in (("latency_setpoint_to_command_ms", "set-point -> command"),
                      ("latency_state_to_command_ms", "state -> command")):
        s = st.get(key)
        if s:
            labels.append(name)
            p50.append(s["p50"])
            p99.append(s["p99"])
    xs = np.arange(len(labels))
    ax1.bar(xs - 0.2, p50, 0.4, label="p50")
    ax1.bar(xs + 0.2, p99, 0.4, label="p99")
    ax1.set_xticks(xs, labels, fontsize=8)
    ax1.legend(fontsize=8)
    ax1.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: timing ({len(log.t)} control periods)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
