"""The in-loop controller: set-points kept and looked up by stamp, each reading stepped at once
(lost ones interpolated), holds, resets, and the entry point the plant node loads it through."""

from __future__ import annotations

from importlib.metadata import entry_points

import numpy as np
import pytest

from delta_control.loop import ControlLoop, make_control_loop
from delta_control.reference import ReferenceSample, SetpointBuffer
from delta_description.errors import InputError, ParameterError
from delta_sim.backend import JointSample

DT_NS = 4_000_000
DT = DT_NS * 1e-9
Q0 = np.array([0.5, 0.45, 0.6])


def _params(controller: str = "pdg", actuation: str = "torque") -> dict[str, object]:
    return {"robot": "thesis_delta", "controller": controller, "model_error": 0.0, "actuation": actuation,
            "rate_hz": 1.0 / DT, "initial_position_rad": Q0.tolist(), "setpoint_timeout_s": 0.5}


def _quadratic(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A joint motion whose Taylor expansion of order 2 is exact."""
    a = np.array([0.3, -0.2, 0.1])
    v0 = np.array([0.1, 0.05, -0.2])
    t = t[:, None]
    return Q0 + v0 * t + 0.5 * a * t**2, v0 + a * t, np.broadcast_to(a, (t.shape[0], 3)).copy()


def test_buffer_lookup_carries_samples_forward_exactly_and_caps_extrapolation() -> None:
    buf = SetpointBuffer(max_extrapolation_s=0.02)
    assert buf.at(0) is None and buf.newest is None
    stamps = np.arange(50) * DT_NS
    q, qd, qdd = _quadratic(stamps * 1e-9)
    for j, t in enumerate(stamps):
        buf.add(int(t), ReferenceSample(t * 1e-9, q[j], qd[j], qdd[j]))
    rng = np.random.default_rng(3)
    for t in rng.uniform(0.0, stamps[-1], 40).astype(np.int64):
        ref = buf.at(int(t))
        assert ref is not None
        qe, qde, _ = _quadratic(np.array([t * 1e-9]))
        np.testing.assert_allclose(ref.position, qe[0], atol=1e-12)
        np.testing.assert_allclose(ref.velocity, qde[0], atol=1e-12)
    assert buf.exact(int(stamps[7])) is not None and buf.exact(int(stamps[7]) + 1) is None
    first = buf.at(-10**9)  # before the stream: its first sample
    assert first is not None and np.array_equal(first.position, q[0])
    late = buf.at(int(stamps[-1]) + 10**9)  # a stream that stopped 1 s ago: carried 20 ms, no further
    assert late is not None
    np.testing.assert_allclose(late.position, q[-1] + 0.02 * qd[-1] + 0.5 * 0.02**2 * qdd[-1], atol=1e-12)


def test_buffer_segments_resends_capacity_and_pruning() -> None:
    buf = SetpointBuffer(capacity=25)
    offsets = np.arange(13) * DT_NS
    q, qd, qdd = _quadratic(offsets * 1e-9)
    assert buf.add_segment(0, offsets, q, qd, qdd, preview_steps=3) == 10
    s4 = buf.exact(4 * DT_NS)
    assert s4 is not None and s4.preview_length == 3 and s4.preview_dt == pytest.approx(DT)
    np.testing.assert_array_equal(s4.preview_position, q[5:8])
    # a segment no longer than its preview is one sample with the preview it has (lockstep)
    one = SetpointBuffer()
    assert one.add_segment(0, offsets[:3], q[:3], qd[:3], qdd[:3], preview_steps=5) == 1
    assert one.newest is not None and one.newest.preview_length == 2
    # a re-sent older stamp replaces everything from that stamp on
    buf.add(5 * DT_NS, ReferenceSample.hold(np.zeros(3)))
    assert len(buf) == 6 and buf.exact(6 * DT_NS) is None
    assert buf.newest is not None and np.array_equal(buf.newest.position, np.zeros(3))
    for k in range(6, 40):
        buf.add(k * DT_NS, ReferenceSample.hold(np.full(3, k * 1e-3)))
    assert len(buf) == 25 and buf.exact(14 * DT_NS) is None and buf.exact(15 * DT_NS) is not None
    buf.prune_before(30 * DT_NS + 1)  # keeps the newest sample at or before the time (still needed)
    assert buf.exact(29 * DT_NS) is None and buf.exact(30 * DT_NS) is not None
    with pytest.raises(InputError, match="capacity"):
        SetpointBuffer(capacity=0)


def _stream(loop: ControlLoop, t_end_s: float) -> None:
    stamps = np.arange(int(t_end_s / DT) + 1) * DT_NS
    q, qd, qdd = _quadratic(stamps * 1e-9)
    loop.add_setpoint(0, stamps, q, qd, qdd, wall_s=0.0)


def _linear(t: float) -> np.ndarray:
    return Q0 + np.array([0.2, -0.1, 0.05]) * t


def _spy(loop: ControlLoop) -> list[tuple[float, np.ndarray]]:
    """Record (time, measured angles) of every controller step the loop takes (the real step runs)."""
    seen: list[tuple[float, np.ndarray]] = []
    real_step = loop.controller.step

    def recording_step(t: float, measurement: JointSample, reference: ReferenceSample) -> object:
        seen.append((t, np.array(measurement.position_rad)))
        return real_step(t, measurement, reference)

    loop.controller.step = recording_step  # type: ignore[method-assign,assignment]
    return seen


def _feed(loop: ControlLoop, times: np.ndarray) -> None:
    for t in times:
        loop.command(round(float(t) * 1e9), JointSample(float(t), _linear(float(t)), np.zeros(3), np.zeros(3)), 0.0)


def test_each_reading_is_stepped_at_once_with_its_own_angles() -> None:
    """Readings at uneven times (a busy machine, emulated drivers): one step per reading, on the
    reading itself (no resampling delay)."""
    loop = make_control_loop(_params("ctc"))
    _stream(loop, 2.0)
    seen = _spy(loop)
    rng = np.random.default_rng(11)
    times = np.arange(200) * DT + np.concatenate([[0.0], rng.uniform(-0.3, 0.3, 199) * DT])
    _feed(loop, times)
    assert len(seen) == 200 and loop.steps == 200 and loop.resets == 0
    np.testing.assert_array_equal(np.array([t for t, _ in seen]), times)
    np.testing.assert_allclose(np.array([q for _, q in seen]), np.array([_linear(t) for t in times]), atol=1e-15)


def test_missed_readings_are_stepped_with_interpolated_angles_and_early_ones_skipped() -> None:
    loop = make_control_loop(_params("pdg"))
    _stream(loop, 2.0)
    seen = _spy(loop)
    _feed(loop, np.array([0.0, 1.0, 2.0, 5.0]) * DT)  # readings 3 and 4 lost on the way
    np.testing.assert_allclose([t for t, _ in seen], np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]) * DT, atol=1e-15)
    np.testing.assert_allclose(seen[3][1], _linear(3 * DT), atol=1e-12)  # exact for a linear motion
    np.testing.assert_allclose(seen[4][1], _linear(4 * DT), atol=1e-12)
    # a stream three times faster than the control rate is stepped about once per period
    fast = 5 * DT + np.arange(1, 61) * DT / 3
    before = len(seen)
    _feed(loop, fast)
    step_times = np.array([t for t, _ in seen[before:]])
    assert 18 <= step_times.size <= 21
    assert np.all(np.diff(step_times) >= 0.5 * DT - 1e-12)


def test_a_controller_that_spans_intervals_is_stepped_once_after_lost_readings() -> None:
    """Computed torque's observer takes the real interval: readings 3 and 4 lost, it is stepped
    on reading 5 alone (pdg above gets the interpolated periods), and the grid goes on from there."""
    loop = make_control_loop(_params("ctc"))
    assert loop.controller.spans_intervals
    _stream(loop, 2.0)
    seen = _spy(loop)
    _feed(loop, np.array([0.0, 1.0, 2.0, 5.0, 6.0]) * DT)
    # (the steps get the readings' own times: equal to those fed, to the rounding of k * DT)
    np.testing.assert_allclose([t for t, _ in seen], np.array([0.0, 1.0, 2.0, 5.0, 6.0]) * DT, atol=1e-15)
    assert loop.steps == 5 and loop.resets == 0


def test_lookahead_steps_a_predicting_controller_for_the_later_instant() -> None:
    """``lookahead_s``: ctc (it predicts) gets the reference for stamp + look-ahead and the
    look-ahead itself; pdg (it does not) gets the reference at the stamp, and its look-ahead stays 0.
    The set-point stream is quadratic, so the reference at any instant is exact (1e-12 rad)."""
    for name, predicts in (("ctc", True), ("pdg", False)):
        loop = make_control_loop(_params(name))
        _stream(loop, 2.0)
        refs: list[tuple[float, float, np.ndarray]] = []
        real_step = loop.controller.step

        def recording_step(t: float, measurement: JointSample, reference: ReferenceSample,
                           real_step: object = real_step, loop: ControlLoop = loop,
                           refs: list[tuple[float, float, np.ndarray]] = refs) -> object:
            refs.append((t, loop.controller.lookahead_s, np.array(reference.position)))
            return real_step(t, measurement, reference)  # type: ignore[operator]

        loop.controller.step = recording_step  # type: ignore[method-assign,assignment]
        ahead = 0.0013
        times = np.arange(50) * DT + 0.1
        for t in times:
            loop.command(round(float(t) * 1e9), JointSample(float(t), _linear(float(t)), np.zeros(3), np.zeros(3)),
                         0.0, lookahead_s=ahead)
        assert loop.controller.predicts is predicts and len(refs) == 50
        want_t = times + (ahead if predicts else 0.0)
        np.testing.assert_allclose(np.array([r for _, _, r in refs]), _quadratic(want_t)[0], atol=1e-12)
        assert all(la == (ahead if predicts else 0.0) for _, la, _ in refs)


def test_gap_resets_the_controller_and_silence_holds() -> None:
    loop = make_control_loop(_params("ctc"))
    out = loop.command(0, JointSample(0.0, Q0, np.zeros(3), np.zeros(3)), 0.0)
    assert out is not None and out.holding and out.reason == "no set-point yet"
    _stream(loop, 1.0)
    for k in range(1, 20):
        loop.command(k * DT_NS, JointSample(k * DT, Q0, np.zeros(3), np.zeros(3)), 0.01 * k)
    assert loop.resets == 0
    t = 19 * DT + 0.2  # 200 ms without a reading: stale filters/observer are reset
    out = loop.command(round(t * 1e9), JointSample(t, Q0, np.zeros(3), np.zeros(3)), 0.3)
    assert loop.resets == 1 and out is not None and not out.holding
    # set-points silent for longer than setpoint_timeout_s: hold the newest set-point's position
    newest = loop.buffer.newest
    assert newest is not None
    out = loop.command(round((t + DT) * 1e9), JointSample(t + DT, Q0, np.zeros(3), np.zeros(3)), 5.0)
    assert out is not None and out.holding and out.reason.startswith("set-points silent for 5.00 s")
    np.testing.assert_array_equal(loop.hold_ref.position, newest.position)
    np.testing.assert_array_equal(loop.hold_ref.velocity, np.zeros(3))


def test_refusals() -> None:
    with pytest.raises(ParameterError, match="setpoint_timeout_s"):
        ControlLoop(make_control_loop(_params()).controller, Q0, 0.0)
    with pytest.raises(ParameterError, match="unknown controller 'lqr'"):
        make_control_loop({**_params(), "controller": "lqr"})
    loop = make_control_loop(_params())
    _stream(loop, 0.5)
    bad = JointSample(0.0, np.full(3, 0.5), np.zeros(3), np.zeros(3))
    object.__setattr__(bad, "position_rad", np.array([np.nan, 0.5, 0.5]))
    with pytest.raises(InputError):
        loop.command(0, bad, 0.0)


def test_the_plant_node_finds_the_loop_through_its_entry_point() -> None:
    found = [e for e in entry_points(group="delta.control_loops") if e.name == "default"]
    assert len(found) == 1
    loop = found[0].load()(_params("mpc", "motor"))
    assert isinstance(loop, ControlLoop) and loop.controller.kind == "voltage" and loop.preview_steps > 0
