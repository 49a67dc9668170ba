"""Closed-chain coordinates of the Delta from its three actuated angles (scalar fast path).

The dynamics are integrated in the actuated coordinates ``theta``; every other coordinate of
the Pinocchio tree (platform translation, the two universal-joint angles at each elbow) and
its rate is computed here in closed form, so the loops are closed exactly by construction.
Plain Python floats throughout: for three arms this is several times faster than numpy on
tiny arrays, and this code runs four times per plant step.

Conventions (docs/conventions.md): elbow ``B_i = Rz(phi_i) [f + l_a cos th, 0, -l_a sin th]``,
platform joint ``C_i = p + Rz(phi_i) [e, 0, 0]``, loop closure ``|B_i - C_i| = l_b``.

Pinocchio coordinates (see :mod:`delta_sim.pinocchio_model`), 12 in all::

    q = [px, py, pz,  th_1, a_1, b_1,  th_2, a_2, b_2,  th_3, a_3, b_3]

where ``a_i`` (about the shoulder-parallel axis y of the upper arm) and ``b_i`` (about the
forearm's x axis after that) are the universal-joint angles at elbow ``i``. With
``psi_i = th_i + a_i`` the forearm's unit direction from elbow to platform joint, in the
arm's azimuth frame ``Rz(phi_i)^T``, is ``u = (-sin psi cos b, sin b, -cos psi cos b)``.
"""

from __future__ import annotations

import math
import typing

from delta_description import Robot
from delta_description.errors import SingularityError, UnreachableError

#: Smallest allowed det of the loop-closure matrix A (rows w_i = C_i - B_i), in units of
#: l_b^3 and with the sign of the home pose's det: below it the platform is at (or, with the
#: opposite sign, past) a direct-kinematic (type-2) singularity, where the joint rates no
#: longer determine the platform velocity. Typical working poses have |det| / l_b^3 ~ 0.1-1.
MIN_DET_FRACTION = 1e-4

#: Indices into the Pinocchio configuration (nq = nv = 12).
Q_PLATFORM = (0, 1, 2)
Q_SHOULDER = (3, 6, 9)
Q_ELBOW_A = (4, 7, 10)
Q_ELBOW_B = (5, 8, 11)


#: What :meth:`ChainGeometry.positions` returns: q, p, d_i, adjugate of A, 1/det A, per-arm terms.
_Positions = tuple[list[float], tuple[float, float, float], list[float], tuple[float, ...], float,
                   list[tuple[float, float, float, float, float, float, float]]]


class ChainGeometry:
    """Scalar closed-form kinematics of one Delta geometry (the forward solution below the base).

    Args:
        robot: the robot; only ``robot.geometry`` is used.
    """

    def __init__(self, robot: Robot) -> None:
        g = robot.geometry
        self.f = g.base_radius
        self.e = g.platform_radius
        self.la = g.upper_arm_length
        self.lb = g.forearm_length
        self.phis = tuple(2.0 * math.pi * k / 3.0 for k in range(3))
        self.cphi = tuple(math.cos(p) for p in self.phis)
        self.sphi = tuple(math.sin(p) for p in self.phis)
        self.det_sign = 1.0
        self.det_sign = math.copysign(1.0, self._det(*self._home()))

    def _home(self) -> tuple[float, float, float]:
        """A pose in the working assembly mode: all arms at the same angle, loop closed."""
        for th in (0.0, 0.3, 0.6, 0.9, -0.3, 1.2):
            try:
                self.platform_position(th, th, th)
                return th, th, th
            except UnreachableError:
                continue
        raise UnreachableError("no symmetric pose closes the loops")

    def _det(self, t1: float, t2: float, t3: float) -> float:
        p = self.platform_position(t1, t2, t3)
        (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = (
            (p[0] - x, p[1] - y, p[2] - z) for x, y, z in self.sphere_centres(t1, t2, t3))
        return (a11 * (a22 * a33 - a23 * a32) + a12 * (a23 * a31 - a21 * a33)
                + a13 * (a21 * a32 - a22 * a31))

    def _singular(self, t: tuple[float, float, float], det: float) -> typing.NoReturn:
        limit = MIN_DET_FRACTION * self.lb**3
        raise SingularityError(
            f"joint angles {t} rad are at or past a direct-kinematic singularity: det of the "
            f"loop-closure matrix {det * self.det_sign:.3g} m^3 (sign of the working mode), "
            f"must be >= {limit:.3g} m^3")

    # ------------------------------------------------------------------------------------
    def sphere_centres(self, t1: float, t2: float, t3: float) -> list[tuple[float, float, float]]:
        """``S_i = B_i - Rz(phi_i)[e,0,0]``: the platform centre lies at ``l_b`` from each."""
        out = []
        for th, c, s in zip((t1, t2, t3), self.cphi, self.sphi, strict=True):
            r = self.f - self.e + self.la * math.cos(th)
            out.append((r * c, r * s, -self.la * math.sin(th)))
        return out

    def platform_position(self, t1: float, t2: float, t3: float) -> tuple[float, float, float]:
        """Platform centre (base frame, m) for joint angles (rad): trilateration, lower branch.

        Raises:
            UnreachableError: the three forearms cannot close the loops at these angles.
        """
        (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = self.sphere_centres(t1, t2, t3)
        return self._trilaterate((t1, t2, t3), x1, y1, z1, x2, y2, z2, x3, y3, z3)

    def _trilaterate(self, t: tuple[float, float, float], x1: float, y1: float, z1: float, x2: float, y2: float,
                     z2: float, x3: float, y3: float, z3: float) -> tuple[float, float, float]:
        """The point at ``l_b`` from the three sphere centres S_i, below their plane (the platform)."""
        dx, dy, dz = x2 - x1, y2 - y1, z2 - z1
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d < 1e-12:
            raise UnreachableError(f"joint angles {t} rad: two elbows coincide")
        exx, exy, exz = dx / d, dy / d, dz / d
        gx, gy, gz = x3 - x1, y3 - y1, z3 - z1
        i = exx * gx + exy * gy + exz * gz
        hx, hy, hz = gx - i * exx, gy - i * exy, gz - i * exz
        j = math.sqrt(hx * hx + hy * hy + hz * hz)
        if j < 1e-12:
            raise UnreachableError(f"joint angles {t} rad: the elbows are collinear")
        eyx, eyy, eyz = hx / j, hy / j, hz / j
        ezx = exy * eyz - exz * eyy
        ezy = exz * eyx - exx * eyz
        ezz = exx * eyy - exy * eyx
        x = 0.5 * d
        y = (i * i + j * j) / (2.0 * j) - i * x / j
        zz = self.lb * self.lb - x * x - y * y
        if zz < 0.0:
            self._unreachable(t, zz)
        z = math.sqrt(zz)
        if ezz > 0.0:  # take the solution below the plane of the sphere centres
            z = -z
        return (x1 + x * exx + y * eyx + z * ezx,
                y1 + x * exy + y * eyy + z * ezy,
                z1 + x * exz + y * eyz + z * ezz)

    # ------------------------------------------------------------------------------------
    def full_state(self, t: tuple[float, float, float], td: tuple[float, float, float]
                   ) -> tuple[list[float], list[float], tuple[float, float, float], list[float]]:
        """Loop-consistent Pinocchio ``q`` and ``v`` (12 each) for actuated angles and rates.

        Returns:
            ``(q, v, p, pdot)``: the Pinocchio configuration and velocity, the platform
            position (m) and velocity (m/s) in the base frame.

        Raises:
            UnreachableError: outside the reachable set.
            SingularityError: at a direct-kinematic singularity (the platform velocity is
                not determined by the joint rates).
        """
        # One fused pass (the plant calls this 4 times per step): the same equations as
        # positions() + velocities(), which tests compare against it.
        la, lb, fe = self.la, self.lb, self.f - self.e
        c1, c2, c3 = self.cphi
        s1, s2, s3 = self.sphi
        t1, t2, t3 = t
        st1, st2, st3 = math.sin(t1), math.sin(t2), math.sin(t3)
        ct1, ct2, ct3 = math.cos(t1), math.cos(t2), math.cos(t3)
        r1, r2, r3 = fe + la * ct1, fe + la * ct2, fe + la * ct3
        x1, y1, z1 = r1 * c1, r1 * s1, -la * st1
        x2, y2, z2 = r2 * c2, r2 * s2, -la * st2
        x3, y3, z3 = r3 * c3, r3 * s3, -la * st3
        px, py, pz = self._trilaterate(t, x1, y1, z1, x2, y2, z2, x3, y3, z3)
        # rows of A: w_i = p - S_i
        a11, a12, a13 = px - x1, py - y1, pz - z1
        a21, a22, a23 = px - x2, py - y2, pz - z2
        a31, a32, a33 = px - x3, py - y3, pz - z3
        w1r, w2r, w3r = c1 * a11 + s1 * a12, c2 * a21 + s2 * a22, c3 * a31 + s3 * a32
        m11, m12, m13 = a22 * a33 - a23 * a32, a13 * a32 - a12 * a33, a12 * a23 - a13 * a22
        m21, m22, m23 = a23 * a31 - a21 * a33, a11 * a33 - a13 * a31, a13 * a21 - a11 * a23
        m31, m32, m33 = a21 * a32 - a22 * a31, a12 * a31 - a11 * a32, a11 * a22 - a12 * a21
        det = a11 * m11 + a12 * m21 + a13 * m31
        if det * self.det_sign < MIN_DET_FRACTION * lb**3:
            self._singular(t, det)
        inv = 1.0 / det
        td1, td2, td3 = td
        b1 = -la * (st1 * w1r + ct1 * a13) * td1
        b2 = -la * (st2 * w2r + ct2 * a23) * td2
        b3 = -la * (st3 * w3r + ct3 * a33) * td3
        vx = (m11 * b1 + m12 * b2 + m13 * b3) * inv
        vy = (m21 * b1 + m22 * b2 + m23 * b3) * inv
        vz = (m31 * b1 + m32 * b2 + m33 * b3) * inv
        il = 1.0 / lb
        q = [px, py, pz]
        v = [vx, vy, vz]
        for th, thd, c, s, st, ct, wx, wy, wz, war in (
                (t1, td1, c1, s1, st1, ct1, a11, a12, a13, w1r),
                (t2, td2, c2, s2, st2, ct2, a21, a22, a23, w2r),
                (t3, td3, c3, s3, st3, ct3, a31, a32, a33, w3r)):
            ux, uy, uz = war * il, (c * wy - s * wx) * il, wz * il
            bdr = -la * st * thd
            wdx, wdy = vx - bdr * c, vy - bdr * s
            udx, udy, udz = (c * wdx + s * wdy) * il, (c * wdy - s * wdx) * il, (vz + la * ct * thd) * il
            rho2 = ux * ux + uz * uz
            q += (th, math.atan2(-ux, -uz) - th, math.asin(max(-1.0, min(1.0, uy))))
            v += (thd, (uz * udx - ux * udz) / rho2 - thd, udy / math.sqrt(rho2))
        return q, v, (px, py, pz), [vx, vy, vz]

    def _unreachable(self, t: tuple[float, float, float], zz: float) -> typing.NoReturn:
        raise UnreachableError(
            f"joint angles {t} rad are outside the reachable set: the forearms "
            f"(l_b = {self.lb} m) cannot reach a common platform position "
            f"(loop-closure defect {-zz:.3g} m^2)")

    def positions(self, t: tuple[float, float, float]) -> _Positions:
        """Configuration ``q`` (12), platform position and the terms the velocities reuse."""
        t1, t2, t3 = t
        px, py, pz = self.platform_position(t1, t2, t3)
        la, lb = self.la, self.lb
        inv_lb = 1.0 / lb
        # w_i = C_i - B_i = p - S_i; d_i = w_i . dB_i/dth_i
        ws = []
        ds = []
        q = [px, py, pz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        arms = []
        for k in range(3):
            th = t[k]
            c, s = self.cphi[k], self.sphi[k]
            st, ct = math.sin(th), math.cos(th)
            r = self.f - self.e + la * ct
            wx, wy, wz = px - r * c, py - r * s, pz + la * st
            war = c * wx + s * wy
            ws.append((wx, wy, wz))
            ds.append(-la * (st * war + ct * wz))
            ux, uy, uz = war * inv_lb, (-s * wx + c * wy) * inv_lb, wz * inv_lb
            uy = max(-1.0, min(1.0, uy))
            psi = math.atan2(-ux, -uz)
            q[3 + 3 * k] = th
            q[4 + 3 * k] = psi - th
            q[5 + 3 * k] = math.asin(uy)
            arms.append((c, s, st, ct, ux, uz, ux * ux + uz * uz))
        (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = ws
        cof = (a22 * a33 - a23 * a32, a13 * a32 - a12 * a33, a12 * a23 - a13 * a22,
               a23 * a31 - a21 * a33, a11 * a33 - a13 * a31, a13 * a21 - a11 * a23,
               a21 * a32 - a22 * a31, a12 * a31 - a11 * a32, a11 * a22 - a12 * a21)
        det = a11 * cof[0] + a12 * cof[3] + a13 * cof[6]
        if det * self.det_sign < MIN_DET_FRACTION * lb**3:
            self._singular(t, det)
        return q, (px, py, pz), ds, cof, 1.0 / det, arms

    def velocities(self, pos: _Positions, td: tuple[float, float, float]
                   ) -> tuple[list[float], list[float]]:
        """Velocity ``v`` (12) and platform velocity (m/s) for joint rates ``td``."""
        _, _, ds, cof, inv, arms = pos
        la, inv_lb = self.la, 1.0 / self.lb
        b1, b2, b3 = ds[0] * td[0], ds[1] * td[1], ds[2] * td[2]
        # Cramer's rule: A pdot = b, A's rows the w_i (cof = adjugate, row-major)
        vx = (cof[0] * b1 + cof[1] * b2 + cof[2] * b3) * inv
        vy = (cof[3] * b1 + cof[4] * b2 + cof[5] * b3) * inv
        vz = (cof[6] * b1 + cof[7] * b2 + cof[8] * b3) * inv
        v = [vx, vy, vz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        for k in range(3):
            thd = td[k]
            c, s, st, ct, ux, uz, rho2 = arms[k]
            # dB/dt = thd * Rz(phi) [-la sin th, 0, -la cos th]
            bdr = -la * st * thd
            wdx, wdy, wdz = vx - bdr * c, vy - bdr * s, vz + la * ct * thd
            udx, udy, udz = (c * wdx + s * wdy) * inv_lb, (-s * wdx + c * wdy) * inv_lb, wdz * inv_lb
            v[3 + 3 * k] = thd
            v[4 + 3 * k] = (uz * udx - ux * udz) / rho2 - thd
            v[5 + 3 * k] = udy / math.sqrt(rho2)
        return v, [vx, vy, vz]

    def basis(self, t: tuple[float, float, float]) -> tuple[list[float], list[list[float]]]:
        """Configuration ``q`` (12) and the rows of ``S = dq/dtheta`` (3 lists of 12)."""
        pos = self.positions(t)
        cols = [self.velocities(pos, e)[0] for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                     (0.0, 0.0, 1.0))]
        return pos[0], cols
