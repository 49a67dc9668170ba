"""The serial bridge's settings, declared once (ROS-free).

Every field of :class:`SerialConfig` is declared with :func:`delta_description.settings.setting`:
type, range, unit, default and description are written here only. From the declarations come the
plant node's ROS parameters (prefix ``serial.``: ``serial.port``, ``serial.baud``, ...), the
shipped defaults file and the ``delta hw`` flags (``--port``, ``--baud``, ...).

Per-joint values are triples in shoulder_1..3 order.

Ranges: where the old bridge and the old plant-node parameter table disagreed, the wider range
is kept: ``counts_per_rev`` and ``gear_ratio`` only need to be > 0 (the node had [1, 1e7] and
[0.01, 1e4]); ``offset_rad`` and ``home_switch_rad`` only need to be finite (the node had
[-10, 10] and [-3.2, 3.2]); ``baud`` keeps the node's upper limit of 12 Mbaud (the bridge had
none; no UART adapter goes faster).
"""

from __future__ import annotations

from dataclasses import dataclass

from delta_description.errors import ParameterError
from delta_description.settings import setting, validate_settings
from delta_sim.hardware import protocol as P

#: ``watchdog_action`` -> what the drivers do when commands stop.
WATCHDOG_ACTIONS: dict[str, P.WatchdogAction] = {
    "coast": P.WatchdogAction.COAST, "brake": P.WatchdogAction.BRAKE, "hold": P.WatchdogAction.HOLD}
#: ``homing``: "switch" = home on the home switches; "none" = trust ``offset_rad``.
HOMING_MODES: tuple[str, ...] = ("switch", "none")
#: ``deactivate_action``: what the plant node's lifecycle *deactivate* does.
DEACTIVATE_ACTIONS: tuple[str, ...] = ("hold", "brake")
#: ``reading_stamp``: a joint state's stamp is when the boards took it, or when it arrived.
READING_STAMPS: tuple[str, ...] = ("taken", "arrival")


#: Bits on the line per byte with 8N1 framing (start + 8 data + stop).
BITS_PER_BYTE_8N1 = 10


def status_line_bits_per_s(rate_hz: float) -> float:
    """Line rate the drivers' STATUS stream takes at ``rate_hz`` frames per second, bit/s (8N1):
    what ``baud`` must carry (docs/serial_protocol.md, "Physical layer and rates")."""
    return P.encoded_size(P.MsgType.STATUS) * BITS_PER_BYTE_8N1 * float(rate_hz)


@dataclass(frozen=True)
class SerialConfig:
    """Everything the bridge needs to know about the port, the drivers and the joints.

    Each field's description, unit and range are in its declaration (``ros2 param describe``
    and ``delta hw --help`` show them). ``rate_hz`` is not a ROS parameter of its own: the plant
    node fills it from its ``rate_hz``.
    """

    port: str = setting("", "serial device of the driver boards (e.g. /dev/ttyUSB0)", flag="--port")
    baud: int = setting(921600, "baud rate (8N1; a pseudo-terminal ignores it, but it must carry the STATUS "
                        f"stream of rate_hz: {status_line_bits_per_s(1.0):.0f} bits per frame)", unit="baud", min=9600,
                        max=12_000_000, flag="--baud")
    rate_hz: float = setting(500.0, "status/command exchange rate asked of the drivers (their status periods "
                             "are 0.5..20 ms)", unit="Hz", min=50.0, max=2000.0, param=None)
    counts_per_rev: tuple[float, float, float] = setting(
        (2048.0, 2048.0, 2048.0), "encoder counts per motor revolution (after x4 decoding), per joint",
        flag="--counts-per-rev")
    gear_ratio: tuple[float, float, float] = setting(
        (31.0, 31.0, 31.0), "motor revolutions per joint revolution, per joint", flag="--gear-ratio")
    direction: tuple[float, float, float] = setting(
        (1.0, 1.0, 1.0), "+1 or -1 per joint: sign between the drivers' counts/duty/current and the joint angle",
        min=-1.0, max=1.0, flag="--direction")
    offset_rad: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "joint angle at zero encoder counts, rad (used when homing = 'none'; homing measures it)",
        unit="rad", flag="--offset")
    homing: str = setting("switch", "'switch' (home each joint on its home switch at start) or 'none' (the robot "
                          "was powered up in the pose offset_rad)", choices=HOMING_MODES, flag="--homing")
    home_switch_rad: tuple[float, float, float] = setting(
        (-0.5, -0.5, -0.5), "joint angle at which each home switch trips, rad", unit="rad", flag="--home-switch")
    homing_speed_rad_s: float = setting(0.5, "joint speed of the fast homing approach and peak speed of the move "
                                        "to the start pose, rad/s", unit="rad/s", min=0.01, max=4.0,
                                        flag="--homing-speed")
    homing_timeout_s: float = setting(30.0, "give up connecting, and give up homing + moving to the start pose, "
                                      "after this long, s", unit="s", min=1.0, max=600.0, flag="--homing-timeout")
    status_timeout_s: float = setting(0.1, "driver status older than this = drivers silent: stop commanding, s",
                                      unit="s", min=0.005, max=5.0, flag="--status-timeout")
    driver_watchdog_s: float = setting(0.25, "the drivers' own timeout without a command, s", unit="s",
                                       min=0.005, max=5.0, flag="--watchdog")
    watchdog_action: str = setting("hold", "what the drivers do when commands stop for driver_watchdog_s",
                                   choices=tuple(WATCHDOG_ACTIONS), flag="--watchdog-action")
    velocity_filter_s: float = setting(0.002, "time constant of the velocity low-pass, s (0 = raw backward "
                                       "difference; delay = half a status period + this)", unit="s", min=0.0,
                                       max=1.0, flag="--velocity-filter")
    current_limit_a: float = setting(30.0, "the drivers' over-current trip, A", unit="A", min=0.1, max=65.0,
                                     flag="--current-limit")
    encoder_mismatch_rad_s: float = setting(0.02, "filtered difference between the back-EMF speed and the "
                                            "encoder speed that counts as an encoder failure, rad/s",
                                            unit="rad/s", min=0.01, max=100.0, flag="--encoder-mismatch")
    reconnect_period_s: float = setting(0.5, "how often a lost serial device is reopened, s", unit="s",
                                        min=0.01, max=60.0, flag="--reconnect-period")
    command_max_age_s: float = setting(0.02, "a command answering a joint state older than this is dropped "
                                       "(counted as stale; the plant node checks it), s", unit="s", min=0.001,
                                       max=10.0, flag="--command-max-age")
    reading_stamp: str = setting("taken", "when a joint state is stamped: 'taken' (when the boards sampled it: "
                                 "their driver_time_us on the host's clock, from PING/PONG and the STATUS arrivals) "
                                 "or 'arrival' (when the bridge received it)", choices=READING_STAMPS,
                                 flag="--reading-stamp")
    clock_sync_period_s: float = setting(0.05, "how often the bridge PINGs the drivers to map their clock onto the "
                                         "host's (reading_stamp 'taken'), s", unit="s", min=0.005, max=10.0,
                                         flag="--clock-sync-period")
    delay_compensation: bool = setting(True, "the in-loop controller acts on the state predicted, and the set-point "
                                       "looked up, for the instant its command reaches the drivers (reading age + "
                                       "compute time + half the best PING round trip; needs reading_stamp 'taken' "
                                       "and a controller that predicts: ctc)", flag="--delay-compensation")
    expected_boot_id: int = setting(0, "boot id the drivers must report at connect (CONFIG_ACK), to be sure "
                                    "they did not restart since they were homed; 0 = accept any", min=0,
                                    max=0xFFFFFFFF, flag="--boot-id")
    deactivate_action: str = setting("hold", "what lifecycle deactivate does: 'hold' (the bridge holds the "
                                     "joints where they are) or 'brake' (drivers disabled)",
                                     choices=DEACTIVATE_ACTIONS, flag="--deactivate-action")

    def __post_init__(self) -> None:
        validate_settings(self, "serial")
        if any(c <= 0.0 for c in self.counts_per_rev) or any(g <= 0.0 for g in self.gear_ratio):
            raise ParameterError(f"serial: counts_per_rev = {list(self.counts_per_rev)} and gear_ratio = "
                                 f"{list(self.gear_ratio)} must all be > 0")
        if any(d not in (1.0, -1.0) for d in self.direction):
            raise ParameterError(f"serial: direction = {list(self.direction)} must be +1 or -1 per joint")
        need = status_line_bits_per_s(self.rate_hz)
        if need > self.baud:
            raise ParameterError(
                f"serial: baud = {self.baud} cannot carry the drivers' STATUS stream at rate_hz = {self.rate_hz:g}: "
                f"{P.encoded_size(P.MsgType.STATUS)}-byte frames need {need:.0f} bit/s (8N1); raise the baud "
                f"rate (boards and bridge alike) or lower the rate to <= {self.baud / need * self.rate_hz:.0f} Hz")

    @property
    def status_period_s(self) -> float:
        """Nominal period between two STATUS frames, s (``1 / rate_hz`` as the drivers get it, in us)."""
        return self.driver_config().status_period_us * 1e-6

    def driver_config(self) -> P.Config:
        """The CONFIG frame these settings ask of the drivers."""
        return P.Config(status_period_us=round(1e6 / self.rate_hz), watchdog_ms=round(self.driver_watchdog_s * 1e3),
                        watchdog_action=WATCHDOG_ACTIONS[self.watchdog_action],
                        current_limit_ma=round(self.current_limit_a * 1e3), max_duty=P.DUTY_SCALE)


__all__ = ["BITS_PER_BYTE_8N1", "DEACTIVATE_ACTIONS", "HOMING_MODES", "READING_STAMPS", "WATCHDOG_ACTIONS",
           "SerialConfig", "status_line_bits_per_s"]
