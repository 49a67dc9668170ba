"""Wire protocol between the PC and the motor-driver boards (docs/serial_protocol.md).

A frame on the wire is ``COBS(header | payload | crc16) | 0x00``:

* header, 5 bytes: ``version u8`` (= :data:`PROTOCOL_VERSION`), ``type u8``, ``seq u16``,
  ``length u8`` (= payload bytes, at most :data:`MAX_PAYLOAD`);
* payload: the message's fields, little-endian, fixed layout per type (:class:`Command` ...);
* ``crc16``, little-endian: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
  no final xor; ``crc16(b"123456789") == 0x29B1``) over header and payload;
* COBS removes every zero byte so ``0x00`` only ever delimits frames: a receiver resynchronizes
  at the next zero after any corruption.

:class:`FrameParser` is the streaming receiver: bytes in, decoded messages out; every frame that
is corrupt (COBS or CRC), short, oversized, of another version, of an unknown type or with a
wrong length or an invalid field value is counted in :class:`ParserStats` and dropped. It never
raises on input bytes. :class:`SequenceFilter` drops repeated and out-of-order frames by their
16-bit sequence number.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar

from delta_description.errors import DeltaError

PROTOCOL_VERSION = 1
HEADER = struct.Struct("<BBHB")
CRC = struct.Struct("<H")
#: Largest payload a receiver accepts, bytes.
MAX_PAYLOAD = 64
#: Largest decoded frame (header + payload + CRC) and largest COBS-encoded frame (without the
#: delimiter), bytes.
MAX_FRAME = HEADER.size + MAX_PAYLOAD + CRC.size
MAX_ENCODED = MAX_FRAME + 1

#: Fixed-point scales. Duty is Q15 (32767 = +100 %), currents mA, voltages mV.
DUTY_SCALE = 32767
N_MOTORS = 3


class ProtocolError(DeltaError, ValueError):
    """A frame or a message that cannot be encoded or decoded."""


class MsgType(IntEnum):
    """Message type byte. PC -> drivers below 0x80, drivers -> PC from 0x80."""

    COMMAND = 0x01
    ENABLE = 0x02
    CONFIG = 0x03
    PING = 0x04
    STATUS = 0x81
    CONFIG_ACK = 0x83
    PONG = 0x84


class CommandMode(IntEnum):
    """What :class:`Command` values mean."""

    DUTY = 0  #: PWM duty, Q15 (-32767..32767 = -100..+100 %)
    VOLTAGE = 1  #: armature voltage, mV (the driver divides by its measured supply)


class DriverState(IntEnum):
    """State of the driver boards (see the state machine in docs/serial_protocol.md)."""

    DISABLED = 0  #: bridges braked (armature shorted), commands refused
    ENABLED = 1  #: applying commands; the watchdog runs
    WATCHDOG = 2  #: no command within the timeout: applying the configured safe action
    FAULTED = 3  #: a motor fault latched: braked until ENABLE with clear_faults


class WatchdogAction(IntEnum):
    """What the drivers do when commands stop (:class:`Config`)."""

    COAST = 0  #: H-bridge off (high impedance): the arms fall freely
    BRAKE = 1  #: armature shorted (duty 0): back-EMF brakes the motion
    HOLD = 2  #: hold the encoder position where the watchdog tripped (PI on counts)


class MotorFlag(IntFlag):
    """Bits of a motor's ``flags`` byte in :class:`Status`."""

    OVER_CURRENT = 0x01  #: latched: |current| exceeded the configured limit
    ENCODER_ERROR = 0x02  #: latched: quadrature decoder error (illegal transition, lost signal)
    HOME_SWITCH = 0x04  #: live: the joint is at or beyond its home (limit) switch
    DRIVER_FAULT = 0x08  #: latched: the H-bridge reported a fault (over-temperature, short)
    ENABLED = 0x10  #: live: this motor's bridge is driving

    LATCHED = OVER_CURRENT | ENCODER_ERROR | DRIVER_FAULT  #: the bits that latch until cleared


class GlobalFlag(IntFlag):
    """Bits of :attr:`Status.flags`."""

    WATCHDOG_TRIPPED = 0x0001  #: latched until ENABLE with clear_faults
    COMMAND_REJECTED = 0x0002  #: a COMMAND arrived while not ENABLED (since the last status)
    UNDER_VOLTAGE = 0x0004  #: live: supply below 80 % of nominal
    BAD_CONFIG = 0x0008  #: the last CONFIG was refused


def flag_names(flags: int, kind: type[IntFlag]) -> list[str]:
    """Names of the single bits of ``kind`` set in ``flags``, lower case with spaces
    (``flag_names(0x05, MotorFlag) == ["over-current", "home switch"]``)."""
    if not flags:  # the usual case, per STATUS: no enum iteration (it cost ~0.1 ms a STATUS)
        return []
    return [_FLAG_TEXT.get(m.name or "", (m.name or "").lower().replace("_", " "))
            for m in kind if m.value & (m.value - 1) == 0 and flags & m.value]


_FLAG_TEXT = {"OVER_CURRENT": "over-current", "UNDER_VOLTAGE": "under-voltage"}


# ----- CRC and COBS --------------------------------------------------------------------------
def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``crc16(b"123456789") == 0x29B1``): the standard library's
    ``binascii.crc_hqx`` (poly 0x1021, MSB first) started at 0xFFFF, in C."""
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any zero byte (+1 byte per 254).

    Canonical form (Cheshire and Baker's COBS): each zero-delimited block is emitted as
    ``len + 1`` followed by the block; a run of 254 non-zero bytes as ``0xFF`` + the 254 bytes
    (no implied zero); a data end that falls right after such a run adds no further code byte.
    """
    out = bytearray()
    blocks = bytes(data).split(b"\x00")
    last = len(blocks) - 1
    for k, block in enumerate(blocks):
        while len(block) >= 254:
            out.append(255)
            out += block[:254]
            block = block[254:]
            if not block and k == last:
                return bytes(out)
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`.

    Raises:
        ProtocolError: a zero byte inside, or a code byte pointing past the end.
    """
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n:
            raise ProtocolError(f"COBS: bad code byte {code} at offset {i} of {n}")
        block = data[i + 1:end]
        if 0 in block:
            raise ProtocolError("COBS: zero byte inside a frame")
        out += block
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


# ----- messages ------------------------------------------------------------------------------
def _i16(x: float) -> int:
    return max(-32767, min(32767, round(x)))


@dataclass(frozen=True)
class Command:
    """PC -> drivers, type 0x01: one set-point per motor, applied at once (zero-order hold).

    Payload (7 bytes): ``mode u8`` (:class:`CommandMode`), ``value i16[3]`` (duty Q15 or mV).
    Feeds the drivers' watchdog. Refused (flag COMMAND_REJECTED) unless ENABLED.
    """

    TYPE: ClassVar[MsgType] = MsgType.COMMAND
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B3h")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size
    mode: int
    values: tuple[int, int, int]

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.mode, *self.values)

    @classmethod
    def unpack(cls, payload: bytes) -> Command:
        mode, a, b, c = cls.FORMAT.unpack(payload)
        if mode not in (CommandMode.DUTY, CommandMode.VOLTAGE):
            raise ProtocolError(f"COMMAND: unknown mode {mode}")
        if -32768 in (a, b, c):
            raise ProtocolError("COMMAND: value -32768 is reserved")
        return cls(mode, (a, b, c))

    @classmethod
    def duty(cls, duty: tuple[float, float, float] | list[float]) -> Command:
        """A duty command from fractions in [-1, 1] (clipped)."""
        return cls(CommandMode.DUTY, (_i16(duty[0] * DUTY_SCALE), _i16(duty[1] * DUTY_SCALE),
                                      _i16(duty[2] * DUTY_SCALE)))


@dataclass(frozen=True)
class Enable:
    """PC -> drivers, type 0x02: ``enable_mask u8`` (bit i = motor i drives), ``clear_faults u8``.

    Mask 0 disables (brake). Enabling from DISABLED or WATCHDOG, or from FAULTED with
    ``clear_faults = 1`` once no fault condition remains, enters ENABLED with duty 0 and a fresh
    watchdog; latched flags are cleared by ``clear_faults = 1``.
    """

    TYPE: ClassVar[MsgType] = MsgType.ENABLE
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BB")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size
    enable_mask: int
    clear_faults: bool = False

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.enable_mask & 0x07, 1 if self.clear_faults else 0)

    @classmethod
    def unpack(cls, payload: bytes) -> Enable:
        mask, clear = cls.FORMAT.unpack(payload)
        if mask & ~0x07 or clear > 1:
            raise ProtocolError(f"ENABLE: bad mask {mask:#x} or clear_faults {clear}")
        return cls(mask, bool(clear))


@dataclass(frozen=True)
class Config:
    """PC -> drivers, type 0x03 (9 bytes); answered by :class:`ConfigAck`.

    Fields: ``status_period_us u16`` (500..20000), ``watchdog_ms u16`` (5..5000),
    ``watchdog_action u8`` (:class:`WatchdogAction`), ``current_limit_ma u16`` (100..65000),
    ``max_duty u16`` (Q15, 1..32767).
    """

    TYPE: ClassVar[MsgType] = MsgType.CONFIG
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<HHBHH")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size
    status_period_us: int = 2000
    watchdog_ms: int = 200
    watchdog_action: int = WatchdogAction.HOLD
    current_limit_ma: int = 30000
    max_duty: int = DUTY_SCALE

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.status_period_us, self.watchdog_ms, self.watchdog_action,
                                self.current_limit_ma, self.max_duty)

    @classmethod
    def unpack(cls, payload: bytes) -> Config:
        return cls(*cls.FORMAT.unpack(payload))

    def problems(self) -> list[str]:
        """Why a driver would refuse this configuration (empty = acceptable)."""
        out = []
        if not 500 <= self.status_period_us <= 20000:
            out.append(f"status_period_us {self.status_period_us} not in [500, 20000]")
        if not 5 <= self.watchdog_ms <= 5000:
            out.append(f"watchdog_ms {self.watchdog_ms} not in [5, 5000]")
        if self.watchdog_action not in (0, 1, 2):
            out.append(f"watchdog_action {self.watchdog_action} not in {{0, 1, 2}}")
        if self.current_limit_ma < 100:
            out.append(f"current_limit_ma {self.current_limit_ma} < 100")
        if not 1 <= self.max_duty <= DUTY_SCALE:
            out.append(f"max_duty {self.max_duty} not in [1, 32767]")
        return out


@dataclass(frozen=True)
class Ping:
    """PC -> drivers, type 0x04: ``host_time_us u32``; answered at once by :class:`Pong`.

    The heartbeat of an idle link and the round-trip probe. It does *not* feed the motor
    watchdog (only a COMMAND does), so a live PC with a dead controller cannot keep a stale
    command applied.
    """

    TYPE: ClassVar[MsgType] = MsgType.PING
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<I")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size
    host_time_us: int

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.host_time_us & 0xFFFFFFFF)

    @classmethod
    def unpack(cls, payload: bytes) -> Ping:
        return cls(*cls.FORMAT.unpack(payload))


@dataclass(frozen=True)
class MotorStatus:
    """One motor in :class:`Status` (9 bytes): ``counts i32`` (at the sampling instant),
    ``current_ma i16`` and ``duty i16`` (Q15) as means over the period since the previous STATUS
    (so ``V - R i - L di/dt = K N dtheta/dt`` holds exactly between two statuses), ``flags u8``
    (:class:`MotorFlag`)."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct("<ihhB")
    counts: int
    current_ma: int
    duty: int
    flags: int


@dataclass(frozen=True)
class Status:
    """Drivers -> PC, type 0x81, every ``status_period_us`` (40 bytes).

    Header fields: ``driver_time_us u32`` (sampling instant of the counts, wraps every 71.6 min),
    ``ack_seq u16`` (seq of the last COMMAND applied), ``state u8`` (:class:`DriverState`),
    ``flags u16`` (:class:`GlobalFlag`), ``supply_mv u16``, ``rx_errors u16`` (frames the
    drivers dropped, wrapping), then 3 x :class:`MotorStatus`.
    """

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IHBHHH")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size + N_MOTORS * MotorStatus.FORMAT.size
    driver_time_us: int
    ack_seq: int
    state: int
    flags: int
    supply_mv: int
    rx_errors: int
    motors: tuple[MotorStatus, MotorStatus, MotorStatus]

    def pack(self) -> bytes:
        head = self.FORMAT.pack(self.driver_time_us & 0xFFFFFFFF, self.ack_seq & 0xFFFF, self.state,
                                self.flags, self.supply_mv, self.rx_errors & 0xFFFF)
        return head + b"".join(MotorStatus.FORMAT.pack(m.counts, m.current_ma, m.duty, m.flags)
                               for m in self.motors)

    @classmethod
    def unpack(cls, payload: bytes) -> Status:
        n = cls.FORMAT.size
        t, ack, state, flags, supply, rx = cls.FORMAT.unpack(payload[:n])
        if state not in (0, 1, 2, 3):
            raise ProtocolError(f"STATUS: unknown state {state}")
        m = MotorStatus.FORMAT.size
        motors = tuple(MotorStatus(*MotorStatus.FORMAT.unpack(payload[n + j * m:n + (j + 1) * m]))
                       for j in range(N_MOTORS))
        return cls(t, ack, state, flags, supply, rx, (motors[0], motors[1], motors[2]))


@dataclass(frozen=True)
class ConfigAck:
    """Drivers -> PC, type 0x83: ``result u8`` (0 = applied, else refused and nothing changed),
    ``protocol_version u8``, ``boot_id u32`` (random at power-up: a change means the boards
    restarted and the encoder counts were reset), then the active configuration (9 bytes,
    :class:`Config` layout)."""

    TYPE: ClassVar[MsgType] = MsgType.CONFIG_ACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BBI")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size + Config.PAYLOAD_SIZE
    result: int
    protocol_version: int
    boot_id: int
    config: Config

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.result, self.protocol_version, self.boot_id) + self.config.pack()

    @classmethod
    def unpack(cls, payload: bytes) -> ConfigAck:
        n = cls.FORMAT.size
        result, version, boot = cls.FORMAT.unpack(payload[:n])
        return cls(result, version, boot, Config.unpack(payload[n:]))


@dataclass(frozen=True)
class Pong:
    """Drivers -> PC, type 0x84: ``host_time_us u32`` (echoed from the PING), ``driver_time_us u32``."""

    TYPE: ClassVar[MsgType] = MsgType.PONG
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<II")
    PAYLOAD_SIZE: ClassVar[int] = FORMAT.size
    host_time_us: int
    driver_time_us: int

    def pack(self) -> bytes:
        return self.FORMAT.pack(self.host_time_us & 0xFFFFFFFF, self.driver_time_us & 0xFFFFFFFF)

    @classmethod
    def unpack(cls, payload: bytes) -> Pong:
        return cls(*cls.FORMAT.unpack(payload))


Message = Command | Enable | Config | Ping | Status | ConfigAck | Pong
#: Message type byte -> message class (each knows its ``TYPE``, ``PAYLOAD_SIZE``, ``pack``, ``unpack``).
MESSAGE_CLASSES: dict[int, type[Message]] = {c.TYPE: c for c in (Command, Enable, Config, Ping, Status, ConfigAck,
                                                                 Pong)}
#: Payload size of every message type, bytes (from the message classes' layouts).
PAYLOAD_SIZES: dict[int, int] = {t: c.PAYLOAD_SIZE for t, c in MESSAGE_CLASSES.items()}


def encode_frame(msg: Message, seq: int) -> bytes:
    """The bytes on the wire for ``msg`` with sequence number ``seq`` (mod 2^16), delimiter included."""
    payload = msg.pack()
    if len(payload) > MAX_PAYLOAD:  # pragma: no cover - every message type is far below
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = HEADER.pack(PROTOCOL_VERSION, msg.TYPE, seq & 0xFFFF, len(payload)) + payload
    return cobs_encode(raw + CRC.pack(crc16(raw))) + b"\x00"


def encoded_size(msg_type: MsgType) -> int:
    """Bytes on the wire of one frame of ``msg_type`` (COBS overhead and delimiter included)."""
    return HEADER.size + PAYLOAD_SIZES[msg_type] + CRC.size + 2


@dataclass
class ParserStats:
    """What a :class:`FrameParser` has seen. Every counter except ``frames`` and ``bytes`` and
    ``empty`` is a dropped frame."""

    bytes: int = 0
    frames: int = 0
    empty: int = 0  #: back-to-back delimiters (harmless, not an error)
    cobs_errors: int = 0
    short: int = 0
    oversized: int = 0
    crc_errors: int = 0
    bad_version: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    bad_value: int = 0

    @property
    def dropped(self) -> int:
        return (self.cobs_errors + self.short + self.oversized + self.crc_errors + self.bad_version
                + self.unknown_type + self.bad_length + self.bad_value)


@dataclass
class FrameParser:
    """Streaming receiver: :meth:`feed` bytes, get ``(seq, message)`` pairs back.

    Args:
        accept: message types this end accepts (others count as ``unknown_type``); default all.
    """

    accept: frozenset[int] = frozenset(MESSAGE_CLASSES)
    stats: ParserStats = field(default_factory=ParserStats)
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _discarding: bool = False

    def feed(self, data: bytes | bytearray) -> list[tuple[int, Message]]:
        out: list[tuple[int, Message]] = []
        data = bytes(data)
        self.stats.bytes += len(data)
        start, n = 0, len(data)
        while start <= n:
            z = data.find(b"\x00", start)
            chunk = data[start:] if z < 0 else data[start:z]
            if not self._discarding:
                if len(self._buf) + len(chunk) > MAX_ENCODED:
                    self.stats.oversized += 1
                    self._discarding = True
                    self._buf.clear()
                else:
                    self._buf += chunk
            if z < 0:
                break
            if not self._discarding:
                self._frame(bytes(self._buf), out)
            self._discarding = False
            self._buf.clear()
            start = z + 1
        return out

    def _frame(self, enc: bytes, out: list[tuple[int, Message]]) -> None:
        st = self.stats
        if not enc:
            st.empty += 1
            return
        try:
            raw = cobs_decode(enc)
        except ProtocolError:
            st.cobs_errors += 1
            return
        if len(raw) < HEADER.size + CRC.size:
            st.short += 1
            return
        body, (crc,) = raw[:-CRC.size], CRC.unpack(raw[-CRC.size:])
        if crc16(body) != crc:
            st.crc_errors += 1
            return
        version, mtype, seq, length = HEADER.unpack(body[:HEADER.size])
        if version != PROTOCOL_VERSION:
            st.bad_version += 1
            return
        payload = body[HEADER.size:]
        if length != len(payload):
            st.bad_length += 1
            return
        if mtype not in self.accept or mtype not in MESSAGE_CLASSES:
            st.unknown_type += 1
            return
        if len(payload) != PAYLOAD_SIZES[mtype]:
            st.bad_length += 1
            return
        try:
            msg = MESSAGE_CLASSES[mtype].unpack(payload)
        except (ProtocolError, struct.error):
            st.bad_value += 1
            return
        st.frames += 1
        out.append((seq, msg))


def seq_newer(seq: int, last: int) -> bool:
    """``seq`` comes after ``last`` in 16-bit serial-number arithmetic (RFC 1982)."""
    return 0 < ((seq - last) & 0xFFFF) < 0x8000


@dataclass
class SequenceFilter:
    """Accepts frames whose sequence number is newer than the last accepted; counts the rest."""

    last: int | None = None
    duplicates: int = 0
    out_of_order: int = 0
    gaps: int = 0  #: frames missing between accepted ones (lost on the way)

    def accept(self, seq: int) -> bool:
        if self.last is None:
            self.last = seq
            return True
        if seq == self.last:
            self.duplicates += 1
            return False
        if not seq_newer(seq, self.last):
            self.out_of_order += 1
            return False
        self.gaps += ((seq - self.last) & 0xFFFF) - 1
        self.last = seq
        return True

    def reset(self) -> None:
        self.last = None


__all__ = [
    "CRC", "DUTY_SCALE", "HEADER", "MAX_ENCODED", "MAX_FRAME", "MAX_PAYLOAD", "MESSAGE_CLASSES",
    "N_MOTORS", "PAYLOAD_SIZES", "PROTOCOL_VERSION", "Command", "CommandMode", "Config", "ConfigAck",
    "DriverState", "Enable", "FrameParser", "GlobalFlag", "Message", "MotorFlag", "MotorStatus", "MsgType",
    "ParserStats", "Ping", "Pong", "ProtocolError", "SequenceFilter", "Status", "WatchdogAction", "cobs_decode",
    "cobs_encode", "crc16", "encode_frame", "encoded_size", "flag_names", "seq_newer",
]
