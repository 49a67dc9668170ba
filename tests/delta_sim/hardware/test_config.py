"""SerialConfig (delta_sim.hardware.config): one declaration -> parameters, flags, validation."""

from __future__ import annotations

import argparse

import pytest

from delta_description.errors import ParameterError
from delta_description.settings import add_flags, defaults_of, from_params, settings_of, values_from_flags
from delta_sim.hardware import protocol as P
from delta_sim.hardware.config import SerialConfig, status_line_bits_per_s

FIELDS = ("port", "baud", "rate_hz", "counts_per_rev", "gear_ratio", "direction", "offset_rad", "homing",
          "home_switch_rad", "homing_speed_rad_s", "homing_timeout_s", "status_timeout_s", "driver_watchdog_s",
          "watchdog_action", "velocity_filter_s", "current_limit_a", "encoder_mismatch_rad_s", "reconnect_period_s",
          "command_max_age_s", "reading_stamp", "clock_sync_period_s", "delay_compensation", "expected_boot_id",
          "deactivate_action")


def test_every_field_is_a_declared_setting_and_a_serial_parameter_except_rate() -> None:
    assert tuple(name for name, _ in settings_of(SerialConfig)) == FIELDS
    params = defaults_of(SerialConfig, "serial.")
    assert set(params) == {f"serial.{n}" for n in FIELDS if n != "rate_hz"}  # rate_hz: the node's own
    assert params["serial.baud"] == 921600 and params["serial.direction"] == [1.0, 1.0, 1.0]
    for _, s in settings_of(SerialConfig):
        assert s.description and (s.param is None or s.param == "")


def test_delta_hw_flags() -> None:
    ap = argparse.ArgumentParser()
    add_flags(ap, SerialConfig)
    flags = {a.option_strings[0] for a in ap._actions if a.option_strings and a.dest != "help"}
    assert {"--port", "--baud", "--counts-per-rev", "--gear-ratio", "--direction", "--offset", "--homing",
            "--home-switch", "--homing-speed", "--watchdog", "--watchdog-action", "--status-timeout"} <= flags
    args = ap.parse_args(["--port", "/dev/ttyUSB0", "--direction", "1", "-1", "1", "--watchdog-action", "brake",
                          "--watchdog", "0.3"])
    cfg = SerialConfig(**values_from_flags(args, SerialConfig))
    assert cfg.port == "/dev/ttyUSB0" and cfg.direction == (1.0, -1.0, 1.0)
    assert cfg.watchdog_action == "brake" and cfg.driver_watchdog_s == 0.3
    with pytest.raises(SystemExit):
        ap.parse_args(["--homing", "sometimes"])


def test_from_ros_parameters_with_the_node_rate() -> None:
    values = {**defaults_of(SerialConfig, "serial."), "serial.port": "/dev/ttyACM0", "serial.gear_ratio": [10, 20, 30]}
    cfg = from_params(SerialConfig, values, "serial.", rate_hz=250.0)
    assert cfg.port == "/dev/ttyACM0" and cfg.gear_ratio == (10.0, 20.0, 30.0) and cfg.rate_hz == 250.0


@pytest.mark.parametrize(("kw", "message"), [
    ({"direction": (1.0, 0.5, 1.0)}, "direction = [1.0, 0.5, 1.0] must be +1 or -1 per joint"),
    ({"direction": (1.0, -2.0, 1.0)}, "direction[1] = -2.0 is below the minimum -1.0"),
    ({"gear_ratio": (31.0, 0.0, 31.0)}, "gear_ratio = [31.0, 0.0, 31.0] must all be > 0"),
    ({"counts_per_rev": (-1.0, 2048.0, 2048.0)}, "counts_per_rev = [-1.0, 2048.0, 2048.0]"),
    ({"baud": 4800}, "baud = 4800.0 is below the minimum 9600 baud"),
    ({"rate_hz": 3000.0}, "rate_hz = 3000.0 is above the maximum 2000.0 Hz"),
    ({"status_timeout_s": 0.001}, "status_timeout_s = 0.001 is below the minimum 0.005 s"),
    ({"watchdog_action": "pray"}, "watchdog_action = 'pray' is not one of ['coast', 'brake', 'hold']"),
    ({"deactivate_action": "coast"}, "deactivate_action = 'coast' is not one of ['hold', 'brake']"),
    ({"expected_boot_id": 1 << 32}, "expected_boot_id = 4294967296.0 is above the maximum"),
    ({"offset_rad": (0.0, float("nan"), 0.0)}, "offset_rad[1] must be a finite number"),
    ({"home_switch_rad": (0.0, 0.0)}, "home_switch_rad must have 3 values"),
    # the line's capacity: 49-byte STATUS frames x 10 bits (8N1) x 1000 /s = 490 000 bit/s
    ({"rate_hz": 1000.0, "baud": 460800}, "baud = 460800 cannot carry the drivers' STATUS stream at rate_hz = 1000: "
                                          "49-byte frames need 490000 bit/s (8N1); raise the baud rate (boards and "
                                          "bridge alike) or lower the rate to <= 940 Hz"),
    ({"rate_hz": 2000.0}, "baud = 921600 cannot carry the drivers' STATUS stream at rate_hz = 2000"),
])
def test_bad_values_are_refused_naming_value_and_limit(kw: dict, message: str) -> None:
    with pytest.raises(ParameterError, match="serial: ") as exc:
        SerialConfig(port="x", **kw)
    assert message in str(exc.value)


def test_the_line_carries_the_status_stream_up_to_its_baud_rate() -> None:
    # 460 800 baud carries 46 080 bytes/s = 940 STATUS frames/s: 500 Hz (53 %) and 940 Hz fit
    assert status_line_bits_per_s(500.0) == 245000.0
    for rate in (500.0, 940.0):
        assert SerialConfig(port="x", baud=460800, rate_hz=rate).rate_hz == rate
    assert SerialConfig(port="x", rate_hz=1000.0).baud == 921600  # the default carries delta hw's 1 kHz


def test_driver_config() -> None:
    cfg = SerialConfig(port="x", rate_hz=250.0, driver_watchdog_s=0.1, watchdog_action="brake", current_limit_a=12.5)
    assert cfg.driver_config() == P.Config(status_period_us=4000, watchdog_ms=100,
                                           watchdog_action=P.WatchdogAction.BRAKE, current_limit_ma=12500,
                                           max_duty=P.DUTY_SCALE)
    assert cfg.status_period_s == 0.004 and not cfg.driver_config().problems()
