"""The hardware loop's delay in scripted time (delta_control.bench_hw_delay): the thesis circle
through the emulated firmware, what the delay costs and what the compensation gets back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from delta_control.bench_hw_delay import run_delayed_circle
from delta_description.errors import ParameterError


def _rms_mm(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)) * 1e3)


def test_delay_costs_tracking_and_the_compensation_gets_it_back() -> None:
    """250 Hz (delta hw's default), short thesis circle, ctc in the loop, motor actuation.

    * No delay: the mechanism's own floor (quantized counts at 9.9e-5 rad, period means of duty
      and current, 4 ms control period): measured RMS 0.0145 mm; bound 0.02 mm, the encoder's
      quantization carried to the tool: sqrt(3) x (9.9e-5 rad / sqrt(12)) x 0.373 m/rad (the
      thesis robot's Jacobian column at theta = 0.5 rad) = 0.018 mm.
    * 1.5 ms + U(0, 0.5 ms) of delay (what the emulated drivers show here): the error grows with it,
      measured 0.038 mm plain and 0.018 mm compensated (delta bench hw-delay). The runs are scripted
      time with a seeded jitter, so these figures repeat exactly; the bounds say what the mechanism
      allows: plain above 1.8x the floor (a 1.75 ms mean delay at the circle's 0.157 m/s is 0.27 mm of
      lag before feedback, far above the floor), compensated within 1.5x of the floor and under half
      the plain error (the look-ahead removes the mean delay; what is left is the jitter, +/-0.25 ms
      about its mean, a seventh of it). The last bound has the least room: 0.018 / 0.038 = 0.47."""
    floor = run_delayed_circle(250.0, 0.0, compensate=False)
    plain = run_delayed_circle(250.0, 0.0015, 0.0005, compensate=False, seed=1)
    comp = run_delayed_circle(250.0, 0.0015, 0.0005, compensate=True, seed=1)
    assert not (floor.fault or plain.fault or comp.fault)
    assert floor.error_m.size == plain.error_m.size == comp.error_m.size == 750  # 3 s at 250 Hz
    assert _rms_mm(floor.error_m) < 0.02
    assert _rms_mm(plain.error_m) > 1.8 * _rms_mm(floor.error_m)
    assert _rms_mm(comp.error_m) < 1.5 * _rms_mm(floor.error_m)
    assert _rms_mm(comp.error_m) < 0.5 * _rms_mm(plain.error_m)
    assert "compensated" in comp.summary() and "RMS" in comp.summary()


def test_late_boards_neither_latch_the_encoder_check_nor_lose_the_circle() -> None:
    """The boards' process scheduled up to 8 ms late for 30 % of the statuses (seeded; a starved
    emulator: the statuses held up go out at once, the bridge answers the newest), 250 Hz,
    compensated. Before the emulator integrated the current with the physics' quadrature, sent the
    held-up statuses and the observer took the real intervals, this latched a false "encoder
    mismatch" (and the fixed-period observer alone made 19.9 mm RMS). Bound: the lag that 8 ms
    carries at the circle's 0.157 m/s, 1.26 mm, halved (the lateness is mostly smaller and the
    look-ahead counts it); measured 0.13 mm."""
    run = run_delayed_circle(250.0, 0.0015, 0.0005, compensate=True, seed=1, board_late_s=0.008)
    assert not run.fault, run.fault
    assert run.error_m.size == 750
    circle_speed_m_s, lateness_ms = 0.157, 8.0  # the thesis circle's tool speed; the boards' worst lateness
    assert _rms_mm(run.error_m) < 0.5 * circle_speed_m_s * lateness_ms  # (m/s x ms = mm)


@pytest.mark.parametrize(("kw", "match"), [
    ({"rate_hz": 5000.0, "delay_s": 0.0}, "rate must be 50..2000 Hz"),
    ({"rate_hz": 250.0, "delay_s": -1e-3}, "delay_s must be finite and >= 0 s, got -0.001"),
    ({"rate_hz": 250.0, "delay_s": 0.0, "jitter_s": math.nan}, "jitter_s must be finite"),
    ({"rate_hz": 250.0, "delay_s": 0.0, "board_late_s": -1.0}, "board_late_s must be finite and >= 0 s"),
])
def test_bad_settings_are_refused(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        run_delayed_circle(**kw)  # type: ignore[arg-type]
