"""Typed, validated parameters of a 3-DOF Delta robot.

All values are SI: metres, kilograms, seconds, radians, newton metres, volts, amperes.
Every group is a frozen dataclass validated at construction; a bad value raises
:class:`~delta_description.errors.ParameterError` naming the field, the value and the limit.

The packaged default robot (``load_robot()``) is the CAD robot of the thesis (tables 5.1, 5.2,
5.4 and section 5.7). Frames, angle signs and joint names are defined in ``docs/conventions.md``.

Derived inertias
----------------
The thesis gives masses but no inertias (table 5.1). Where a YAML file gives none we use
the thesis's own assumptions (section 2.6.1, eqs. 2.43 and 2.45), which treat each link as a
uniform slender rod:

* upper arm of mass ``m_a`` and length ``l_a``: centre of mass at ``l_a / 2`` from the
  shoulder axis, moment of inertia about the shoulder axis ``m_a l_a^2 / 3``
  (``m l^2 / 12`` about the centre plus ``m (l/2)^2`` by the parallel-axis theorem);
* each forearm rod of mass ``m_b`` and length ``l_b``: centre of mass at mid-length, moment of
  inertia about any axis through the centre perpendicular to the rod ``m_b l_b^2 / 12``, and
  negligible inertia about the rod's own axis.

A parallelogram forearm is two such rods ``forearm_rod_spacing`` apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from delta_description.errors import ParameterError
from delta_description.validation import check_finite, check_non_negative, check_positive

#: Lengths above this many metres are almost certainly given in millimetres.
MAX_PLAUSIBLE_LENGTH_M = 5.0
#: Masses above this many kilograms are almost certainly given in grams.
MAX_PLAUSIBLE_MASS_KG = 100.0

JOINT_NAMES: tuple[str, str, str] = ("shoulder_1", "shoulder_2", "shoulder_3")
PACKAGED_ROBOTS: tuple[str, ...] = ("thesis_delta", "compact_delta")
DEFAULT_ROBOT = "thesis_delta"


def _check_length(where: str, value: Any, *, allow_zero: bool = False) -> float:
    v = check_non_negative(where, value) if allow_zero else check_positive(where, value)
    if v > MAX_PLAUSIBLE_LENGTH_M:
        raise ParameterError(
            f"{where} = {v!r} m is larger than {MAX_PLAUSIBLE_LENGTH_M} m; lengths are in metres "
            f"(was it given in millimetres? {v!r} mm = {v / 1000.0!r} m)"
        )
    return v


def _check_mass(where: str, value: Any, *, allow_zero: bool = False) -> float:
    v = check_non_negative(where, value) if allow_zero else check_positive(where, value)
    if v > MAX_PLAUSIBLE_MASS_KG:
        raise ParameterError(
            f"{where} = {v!r} kg is larger than {MAX_PLAUSIBLE_MASS_KG} kg; masses are in "
            f"kilograms (was it given in grams? {v!r} g = {v / 1000.0!r} kg)"
        )
    return v


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Geometry:
    """Link lengths of the Delta, metres (thesis table 5.2 names in brackets).

    Attributes:
        base_radius: base centre to each shoulder axis [f, L_f].
        platform_radius: platform centre to the midpoint of each forearm's platform joints
            [e, L_e].
        upper_arm_length: shoulder axis to elbow [l_a, L_a].
        forearm_length: elbow to platform joint, the parallelogram's rod length [l_b, L_b].
        forearm_rod_spacing: distance between the two rods of a parallelogram (used by the
            URDF only: the kinematics do not depend on it, and neither do the dynamics, since
            both rods translate with the forearm's centreline, see ``docs/dynamics.md``).
        tool_offset: tool centre point relative to the platform centre, in the platform
            frame (which stays parallel to the base frame), ``(x, y, z)`` metres.
    """

    base_radius: float
    platform_radius: float
    upper_arm_length: float
    forearm_length: float
    forearm_rod_spacing: float = 0.05
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        p = "geometry"
        _set(self, "base_radius", _check_length(f"{p}.base_radius", self.base_radius))
        _set(self, "platform_radius",
             _check_length(f"{p}.platform_radius", self.platform_radius, allow_zero=True))
        _set(self, "upper_arm_length", _check_length(f"{p}.upper_arm_length", self.upper_arm_length))
        _set(self, "forearm_length", _check_length(f"{p}.forearm_length", self.forearm_length))
        _set(self, "forearm_rod_spacing",
             _check_length(f"{p}.forearm_rod_spacing", self.forearm_rod_spacing))
        off = self.tool_offset
        if isinstance(off, (str, bytes)) or not hasattr(off, "__len__") or len(off) != 3:
            raise ParameterError(f"{p}.tool_offset must be a list of 3 numbers (x, y, z) in metres, "
                                 f"got {off!r}")
        checked = tuple(check_finite(f"{p}.tool_offset[{i}]", v) for i, v in enumerate(off))
        for i, v in enumerate(checked):
            if abs(v) > MAX_PLAUSIBLE_LENGTH_M:
                raise ParameterError(f"{p}.tool_offset[{i}] = {v!r} m is implausibly large; "
                                     "lengths are in metres (millimetres given?)")
        _set(self, "tool_offset", checked)
        if self.forearm_rod_spacing >= self.forearm_length:
            raise ParameterError(
                f"{p}.forearm_rod_spacing = {self.forearm_rod_spacing!r} m must be smaller than "
                f"{p}.forearm_length = {self.forearm_length!r} m"
            )


@dataclass(frozen=True)
class Inertia:
    """Masses (kg) and optional inertia overrides of the moving links (thesis table 5.1).

    Attributes:
        upper_arm_mass: one upper arm [m_a].
        forearm_rod_mass: one of the two rods of a parallelogram forearm [m_b].
        platform_mass: the moving platform, tool included [m_tcp].
        payload_mass: a point mass carried at the tool centre point (default 0).
        upper_arm_com_distance: shoulder axis to the upper arm's centre of mass, m
            (``None``: ``l_a / 2``, the uniform rod of the thesis).
        upper_arm_inertia_about_shoulder: upper arm moment of inertia about the shoulder
            axis, kg m^2 (``None``: ``m_a l_a^2 / 3``, the uniform rod of the thesis).
    """

    upper_arm_mass: float
    forearm_rod_mass: float
    platform_mass: float
    payload_mass: float = 0.0
    upper_arm_com_distance: float | None = None
    upper_arm_inertia_about_shoulder: float | None = None

    def __post_init__(self) -> None:
        p = "inertia"
        _set(self, "upper_arm_mass", _check_mass(f"{p}.upper_arm_mass", self.upper_arm_mass))
        _set(self, "forearm_rod_mass", _check_mass(f"{p}.forearm_rod_mass", self.forearm_rod_mass))
        _set(self, "platform_mass", _check_mass(f"{p}.platform_mass", self.platform_mass))
        _set(self, "payload_mass",
             _check_mass(f"{p}.payload_mass", self.payload_mass, allow_zero=True))
        if self.upper_arm_com_distance is not None:
            _set(self, "upper_arm_com_distance",
                 _check_length(f"{p}.upper_arm_com_distance", self.upper_arm_com_distance,
                               allow_zero=True))
        if self.upper_arm_inertia_about_shoulder is not None:
            _set(self, "upper_arm_inertia_about_shoulder",
                 check_positive(f"{p}.upper_arm_inertia_about_shoulder",
                                 self.upper_arm_inertia_about_shoulder))


@dataclass(frozen=True)
class Actuator:
    """The DC gear motor driving each shoulder (thesis table 5.4), as its datasheet gives it.

    Electrical constants (R, K, damping) are derived from these by the motor model in
    ``delta_sim``; this class only holds and validates the datasheet values.

    Attributes:
        armature_inductance_h: armature inductance L, H.
        no_load_speed_rpm: motor shaft speed at rated voltage and no load, rpm.
        rated_speed_rpm: motor shaft speed at rated load, rpm.
        rated_power_w: mechanical output power at rated load, W.
        rated_voltage_v: voltage at which the speeds and power are given, V.
        no_load_current_a: current drawn at no load when supplied with
            ``no_load_current_voltage_v``, A (sets the rotor damping).
        no_load_current_voltage_v: supply voltage of the no-load current measurement, V.
        rotor_inertia_kg_m2: rotor inertia about the motor shaft, kg m^2.
        gear_ratio: reduction ratio (motor speed / joint speed), > 1 for a reducer.
        gear_inertia_kg_m2: gearbox inertia about the output (joint) shaft, kg m^2.
        encoder_counts_per_rev: quadrature encoder counts per motor shaft revolution.
        supply_voltage_v: H-bridge supply; armature voltage saturates at +/- this value, V.
    """

    armature_inductance_h: float = 1.6e-3
    no_load_speed_rpm: float = 1200.0
    rated_speed_rpm: float = 100.0
    rated_power_w: float = 75.0
    rated_voltage_v: float = 24.0
    no_load_current_a: float = 0.2
    no_load_current_voltage_v: float = 1.5
    rotor_inertia_kg_m2: float = 2.5e-5
    gear_ratio: float = 31.0
    gear_inertia_kg_m2: float = 0.05
    encoder_counts_per_rev: int = 2048
    supply_voltage_v: float = 24.0

    def __post_init__(self) -> None:
        p = "actuator"
        for f in fields(self):
            if f.name == "encoder_counts_per_rev":
                continue
            _set(self, f.name, check_positive(f"{p}.{f.name}", getattr(self, f.name)))
        cpr = self.encoder_counts_per_rev
        if isinstance(cpr, bool) or not isinstance(cpr, int) or cpr <= 0:
            raise ParameterError(f"{p}.encoder_counts_per_rev must be a positive integer, got {cpr!r}")
        if self.rated_speed_rpm >= self.no_load_speed_rpm:
            raise ParameterError(
                f"{p}.rated_speed_rpm = {self.rated_speed_rpm!r} must be below "
                f"{p}.no_load_speed_rpm = {self.no_load_speed_rpm!r}"
            )
        if self.gear_ratio < 1.0:
            raise ParameterError(f"{p}.gear_ratio must be >= 1 (a reducer), got {self.gear_ratio!r}")
        if self.no_load_current_voltage_v > self.rated_voltage_v:
            raise ParameterError(
                f"{p}.no_load_current_voltage_v = {self.no_load_current_voltage_v!r} V exceeds "
                f"{p}.rated_voltage_v = {self.rated_voltage_v!r} V"
            )


@dataclass(frozen=True)
class Limits:
    """Operating limits, joint side (after the gearbox).

    Attributes:
        torque_limit_nm: maximum joint torque magnitude, N m (thesis section 5.7: 5 N m).
        joint_min_rad, joint_max_rad: joint angle range, rad (convention: 0 = upper arm
            horizontal pointing outward, positive = elbow below the base plane).
        joint_speed_max_rad_s: maximum joint speed magnitude, rad/s.
        joint_acceleration_max_rad_s2: maximum joint acceleration magnitude for planned
            motions, rad/s^2.
        cartesian_speed_max_m_s: maximum tool speed for planned motions, m/s.
        min_inverse_condition: singularity margin: the smallest allowed reciprocal
            condition number (0, 1] of the kinematic Jacobian factors (see
            ``delta_kinematics``); poses below it count as too close to a singularity.
    """

    torque_limit_nm: float = 5.0
    joint_min_rad: float = -0.7
    joint_max_rad: float = 1.6
    joint_speed_max_rad_s: float = 4.0
    joint_acceleration_max_rad_s2: float = 60.0
    cartesian_speed_max_m_s: float = 1.0
    min_inverse_condition: float = 0.05

    def __post_init__(self) -> None:
        p = "limits"
        for name in ("torque_limit_nm", "joint_speed_max_rad_s", "joint_acceleration_max_rad_s2",
                     "cartesian_speed_max_m_s"):
            _set(self, name, check_positive(f"{p}.{name}", getattr(self, name)))
        lo = check_finite(f"{p}.joint_min_rad", self.joint_min_rad)
        hi = check_finite(f"{p}.joint_max_rad", self.joint_max_rad)
        for name, v in (("joint_min_rad", lo), ("joint_max_rad", hi)):
            if not -math.pi < v < math.pi:
                raise ParameterError(f"{p}.{name} = {v!r} rad is outside (-pi, pi); angles are in "
                                     f"radians (degrees given? {v!r} deg = {math.radians(v)!r} rad)")
        if lo >= hi:
            raise ParameterError(f"{p}.joint_min_rad = {lo!r} must be below {p}.joint_max_rad = {hi!r}")
        _set(self, "joint_min_rad", lo)
        _set(self, "joint_max_rad", hi)
        mic = check_non_negative(f"{p}.min_inverse_condition", self.min_inverse_condition)
        if mic >= 1.0:
            raise ParameterError(f"{p}.min_inverse_condition must be in [0, 1), got {mic!r}")
        _set(self, "min_inverse_condition", mic)


@dataclass(frozen=True)
class Friction:
    """Joint friction (thesis eq. 2.58), joint side: ``tau_f = b w + c tanh(w / w_s)``.

    Attributes:
        viscous_nm_s_per_rad: viscous coefficient b, N m s/rad.
        coulomb_nm: Coulomb level c, N m.
        coulomb_smoothing_rad_s: speed w_s over which the Coulomb term changes sign, rad/s
            (a smooth sign, so the dynamics stay Lipschitz near zero speed).
    """

    viscous_nm_s_per_rad: float = 0.01
    coulomb_nm: float = 0.02
    coulomb_smoothing_rad_s: float = 0.01

    def __post_init__(self) -> None:
        p = "friction"
        _set(self, "viscous_nm_s_per_rad",
             check_non_negative(f"{p}.viscous_nm_s_per_rad", self.viscous_nm_s_per_rad))
        _set(self, "coulomb_nm", check_non_negative(f"{p}.coulomb_nm", self.coulomb_nm))
        _set(self, "coulomb_smoothing_rad_s",
             check_positive(f"{p}.coulomb_smoothing_rad_s", self.coulomb_smoothing_rad_s))


@dataclass(frozen=True)
class Robot:
    """A complete Delta robot description.

    Attributes:
        name: identifier (used in URDF and logs).
        geometry, inertia, actuator, limits, friction: the parameter groups.
        gravity_m_s2: magnitude of gravity, acting along -z of the base frame.
    """

    name: str
    geometry: Geometry
    inertia: Inertia
    actuator: Actuator = field(default_factory=Actuator)
    limits: Limits = field(default_factory=Limits)
    friction: Friction = field(default_factory=Friction)
    gravity_m_s2: float = 9.80665

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ParameterError(f"name must be a non-empty string, got {self.name!r}")
        for name, cls in (("geometry", Geometry), ("inertia", Inertia), ("actuator", Actuator),
                          ("limits", Limits), ("friction", Friction)):
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"{name} must be a {cls.__name__}, got "
                                     f"{type(getattr(self, name)).__name__}")
        _set(self, "gravity_m_s2", check_non_negative("gravity_m_s2", self.gravity_m_s2))
        self._check_workspace_exists()

    def _check_workspace_exists(self) -> None:
        """Refuse a geometry whose forearms cannot close the loop for any allowed angle.

        On the z axis the loop closes iff ``|f - e + l_a cos(theta)| <= l_b`` for some
        ``theta`` in the joint range (the forearm must span the horizontal gap); with no such
        angle the robot has no reachable workspace at all.
        """
        g, lim = self.geometry, self.limits
        thetas = [lim.joint_min_rad + (lim.joint_max_rad - lim.joint_min_rad) * k / 200.0
                  for k in range(201)]
        gap = min(abs(g.base_radius - g.platform_radius + g.upper_arm_length * math.cos(t))
                  for t in thetas)
        if gap >= g.forearm_length:
            raise ParameterError(
                f"geometry has no reachable workspace: the horizontal gap between elbow and "
                f"platform joint is at least {gap:.6g} m over the joint range "
                f"[{lim.joint_min_rad:.4g}, {lim.joint_max_rad:.4g}] rad, but "
                f"geometry.forearm_length = {g.forearm_length!r} m cannot span it"
            )

    # ----- derived quantities -------------------------------------------------------------
    @property
    def upper_arm_com_distance(self) -> float:
        """Shoulder axis to upper-arm centre of mass, m."""
        d = self.inertia.upper_arm_com_distance
        return self.geometry.upper_arm_length / 2.0 if d is None else d

    @property
    def upper_arm_inertia_about_shoulder(self) -> float:
        """Upper-arm moment of inertia about the shoulder axis, kg m^2."""
        i = self.inertia.upper_arm_inertia_about_shoulder
        if i is None:
            return self.inertia.upper_arm_mass * self.geometry.upper_arm_length**2 / 3.0
        return i

    @property
    def forearm_rod_inertia_about_com(self) -> float:
        """One forearm rod's moment of inertia about a transverse axis through its centre."""
        return self.inertia.forearm_rod_mass * self.geometry.forearm_length**2 / 12.0

    @property
    def moving_platform_mass(self) -> float:
        """Platform plus payload, kg (forearm masses not included)."""
        return self.inertia.platform_mass + self.inertia.payload_mass

    # ----- variants -----------------------------------------------------------------------
    def with_payload(self, payload_mass_kg: float) -> Robot:
        """A copy carrying ``payload_mass_kg`` at the tool centre point."""
        return replace(self, inertia=replace(self.inertia, payload_mass=payload_mass_kg))

    def with_mass_error(self, fraction: float) -> Robot:
        """A copy with every mass (and inertia override) scaled by ``1 + fraction``.

        Used to give a controller a deliberately wrong model (``fraction=0.2``: 20 % heavy).
        """
        s = 1.0 + check_finite("mass error fraction", fraction)
        if s <= 0.0:
            raise ParameterError(f"mass error fraction must be > -1, got {fraction!r}")
        i = self.inertia
        return replace(self, inertia=replace(
            i,
            upper_arm_mass=i.upper_arm_mass * s,
            forearm_rod_mass=i.forearm_rod_mass * s,
            platform_mass=i.platform_mass * s,
            payload_mass=i.payload_mass * s,
            upper_arm_inertia_about_shoulder=(None if i.upper_arm_inertia_about_shoulder is None
                                              else i.upper_arm_inertia_about_shoulder * s),
        ))

    def to_dict(self) -> dict[str, Any]:
        """A plain-data dict that :func:`robot_from_dict` turns back into an equal robot."""
        d = asdict(self)
        d["geometry"]["tool_offset"] = list(self.geometry.tool_offset)
        return d


_GROUPS: dict[str, type] = {
    "geometry": Geometry,
    "inertia": Inertia,
    "actuator": Actuator,
    "limits": Limits,
    "friction": Friction,
}
_REQUIRED_GROUPS = ("geometry", "inertia")


def _build_group(cls: type, where: str, data: Any) -> Any:
    if not isinstance(data, Mapping):
        raise ParameterError(f"{where} must be a mapping of fields, got {data!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ParameterError(f"{where}: unknown field(s) {unknown}; expected some of {sorted(known)}")
    from dataclasses import MISSING

    missing = [n for n, f in known.items()
               if f.default is MISSING and f.default_factory is MISSING and n not in data]
    if missing:
        raise ParameterError(f"{where}: missing required field(s) {missing}")
    kwargs = dict(data)
    if "tool_offset" in kwargs and isinstance(kwargs["tool_offset"], list):
        kwargs["tool_offset"] = tuple(kwargs["tool_offset"])
    return cls(**kwargs)


def robot_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Robot:
    """Build and validate a :class:`Robot` from plain data (as loaded from YAML)."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: a robot description must be a mapping, got {data!r}")
    allowed = {"name", "gravity_m_s2", *_GROUPS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ParameterError(f"{source}: unknown top-level key(s) {unknown}; expected {sorted(allowed)}")
    for g in ("name", *_REQUIRED_GROUPS):
        if g not in data:
            raise ParameterError(f"{source}: missing required key '{g}'")
    try:
        kwargs: dict[str, Any] = {"name": data["name"]}
        for key, cls in _GROUPS.items():
            if key in data:
                kwargs[key] = _build_group(cls, key, data[key])
        if "gravity_m_s2" in data:
            kwargs["gravity_m_s2"] = data["gravity_m_s2"]
        return Robot(**kwargs)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def packaged_robot_path(name: str) -> Path:
    """Path of a packaged robot YAML file (``thesis_delta``, ``compact_delta``)."""
    if name not in PACKAGED_ROBOTS:
        raise ParameterError(f"unknown packaged robot {name!r}; available: {list(PACKAGED_ROBOTS)}")
    return Path(str(resources.files("delta_description") / "robots" / f"{name}.yaml"))


def load_robot(path: str | Path | None = None) -> Robot:
    """Load a robot description.

    Args:
        path: a YAML file, or the name of a packaged robot (``thesis_delta`` or
            ``compact_delta``), or ``None`` for the thesis robot.

    Raises:
        ParameterError: the file is missing, not YAML, or holds an invalid description.
    """
    if path is None:
        path = DEFAULT_ROBOT
    if isinstance(path, str) and path in PACKAGED_ROBOTS:
        path = packaged_robot_path(path)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"cannot read robot description {str(p)!r}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"{p}: not valid YAML: {exc}") from None
    return robot_from_dict(data, source=str(p))


__all__ = [
    "Actuator",
    "DEFAULT_ROBOT",
    "Friction",
    "Geometry",
    "Inertia",
    "JOINT_NAMES",
    "Limits",
    "PACKAGED_ROBOTS",
    "Robot",
    "load_robot",
    "packaged_robot_path",
    "robot_from_dict",
]
