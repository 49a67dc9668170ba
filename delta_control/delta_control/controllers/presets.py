"""The thesis's PID gain sets as named presets (same gains on all three joints).

* ``thesis_table_5_3``: torque-driven PD used for the -20 deg step (section 5.7):
  Kp 50 N m/rad, Ki 0, Kd 3 N m s/rad, N 1000 rad/s.
* ``thesis_table_5_5``: voltage-driven PID with the DC motors (section 5.9):
  Kp 90 V/rad, Ki 35 V/(rad s), Kd 2 V s/rad, N 1000 rad/s.
* ``thesis_table_5_6``: torque-driven PID compared with MPC on the 10 deg step (5.13):
  Kp 15 N m/rad, Ki 90 N m/(rad s), Kd 0.5 N m s/rad, N 2000 rad/s.

Other gain sets (any controller's, e.g. tuned by ``delta tune``) are gain files:
:mod:`delta_control.controllers.gain_file`.
"""

from __future__ import annotations

from delta_control.controllers.pid import PIDGains

PID_PRESETS: dict[str, PIDGains] = {
    "thesis_table_5_3": PIDGains(kp=50.0, ki=0.0, kd=3.0, n=1000.0),
    "thesis_table_5_5": PIDGains(kp=90.0, ki=35.0, kd=2.0, n=1000.0),
    "thesis_table_5_6": PIDGains(kp=15.0, ki=90.0, kd=0.5, n=2000.0),
}

__all__ = ["PID_PRESETS"]
