"""The reachable workspace: membership test, sampling, volume and a PNG plot.

The *workspace* is the set of tool positions ``p`` whose elbow-out IK solution exists, lies
within ``[limits.joint_min_rad, limits.joint_max_rad]`` for every joint, and has a singularity
margin ``min(kappa_x, kappa_q) >= limits.min_inverse_condition`` (see
:meth:`DeltaKinematics.inverse_condition`).

Volume method: hit-or-miss Monte Carlo. Points are drawn uniformly (seeded) in an axis-aligned
box that contains the workspace (the bounding box of the FK image of a joint-space grid, padded
by the largest tool displacement one grid step can cause), and each is tested with
:func:`workspace_mask`. The estimate is ``V = V_box * hits / n`` with standard error
``V_box * sqrt(q (1 - q) / n)``, ``q = hits / n``: it converges as ``1 / sqrt(n)``
(:func:`volume_convergence`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from delta_description import load_robot
from delta_description.errors import InputError
from delta_description.validation import BoolArray, FloatArray, as_batch
from delta_kinematics.kinematics import DeltaKinematics

DEFAULT_SAMPLES = 200_000
DEFAULT_SEED = 20261212


@dataclass(frozen=True)
class VolumeEstimate:
    """A Monte Carlo workspace volume.

    Attributes:
        volume_m3: estimated volume, m^3.
        stderr_m3: its standard error (one sigma), m^3.
        samples: number of points drawn.
        hits: how many were in the workspace.
        box_min, box_max: the sampling box corners, m.
    """

    volume_m3: float
    stderr_m3: float
    samples: int
    hits: int
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]


@dataclass(frozen=True)
class JointSample:
    """Uniform joint-space samples that land in the workspace.

    Attributes:
        theta: ``(M, 3)`` joint angles, rad.
        position: ``(M, 3)`` tool positions, m.
        margin: ``(M,)`` singularity margins.
        drawn: how many joint vectors were drawn (``M <= drawn``).
    """

    theta: FloatArray
    position: FloatArray
    margin: FloatArray
    drawn: int


def _check_count(name: str, n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise InputError(f"{name} must be a positive integer, got {n!r}")
    return int(n)


def workspace_mask(kin: DeltaKinematics, position: object) -> BoolArray:
    """Whether each tool position (``(3,)`` or ``(N, 3)``, m) is in the workspace."""
    pos, single = as_batch(position, "position", "m")
    theta = kin.inverse(pos, strict=False)
    ok = np.isfinite(theta).all(axis=1)
    lim = kin.limits
    ok &= np.all((theta >= lim.joint_min_rad) & (theta <= lim.joint_max_rad), axis=1)
    idx = np.flatnonzero(ok)
    if idx.size:
        kx, kq = kin._conditions_at(theta[idx], pos[idx] - kin.tool)
        ok[idx] = np.minimum(kx, kq) >= lim.min_inverse_condition
    return ok[0] if single else ok


def sample_joint_space(kin: DeltaKinematics, samples: int = DEFAULT_SAMPLES,
                       seed: int = DEFAULT_SEED) -> JointSample:
    """Draw ``samples`` joint vectors uniformly in the joint limits (seeded), map them through FK
    and keep those in the workspace (FK solution exists, elbow-out, margin above the limit)."""
    n = _check_count("samples", samples)
    rng = np.random.default_rng(seed)
    lim = kin.limits
    theta = rng.uniform(lim.joint_min_rad, lim.joint_max_rad, size=(n, 3))
    pos = kin.forward(theta, strict=False)
    keep = np.isfinite(pos).all(axis=1)
    theta, pos = theta[keep], pos[keep]
    # FK's lower intersection may belong to an elbow-in pose: keep poses IK reproduces
    back = kin.inverse(pos, strict=False)
    same = np.all(np.abs(back - theta) < 1e-9, axis=1)
    theta, pos = theta[same], pos[same]
    kx, kq = kin._conditions_at(theta, pos - kin.tool)
    margin = np.minimum(kx, kq)
    good = margin >= lim.min_inverse_condition
    return JointSample(theta[good], pos[good], margin[good], n)


def bounding_box(kin: DeltaKinematics, grid: int = 25) -> tuple[FloatArray, FloatArray]:
    """A box ``(lo, hi)`` (m) containing the workspace: the bounding box of the FK image of a
    ``grid^3`` joint grid over the joint limits, padded on every side by the largest distance
    between the images of two neighbouring grid points (so the image of every grid cell is
    inside), and capped at the base plane."""
    lim = kin.limits
    t = np.linspace(lim.joint_min_rad, lim.joint_max_rad, grid)
    theta = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    pos = kin.forward(theta, strict=False)
    cube = pos.reshape(grid, grid, grid, 3)
    steps = [np.linalg.norm(np.diff(cube, axis=ax), axis=-1) for ax in range(3)]
    pad = max(float(np.nanmax(s)) for s in steps)
    pos = pos[np.isfinite(pos).all(axis=1)]
    lo: FloatArray = pos.min(axis=0) - pad
    hi: FloatArray = pos.max(axis=0) + pad
    hi[2] = min(float(hi[2]), float(kin.tool[2]))    # the platform stays below the base plane
    return lo, hi


def estimate_volume(kin: DeltaKinematics, samples: int = DEFAULT_SAMPLES,
                    seed: int = DEFAULT_SEED) -> VolumeEstimate:
    """Hit-or-miss Monte Carlo volume of the workspace, m^3 (see the module docstring)."""
    n = _check_count("samples", samples)
    lo, hi = bounding_box(kin)
    rng = np.random.default_rng(seed)
    box = float(np.prod(hi - lo))
    hits = 0
    block = 1 << 17
    for start in range(0, n, block):
        m = min(block, n - start)
        pts = lo + (hi - lo) * rng.random((m, 3))
        hits += int(workspace_mask(kin, pts).sum())
    q = hits / n
    return VolumeEstimate(volume_m3=box * q, stderr_m3=box * math.sqrt(q * (1.0 - q) / n),
                          samples=n, hits=hits,
                          box_min=(float(lo[0]), float(lo[1]), float(lo[2])),
                          box_max=(float(hi[0]), float(hi[1]), float(hi[2])))


def volume_convergence(kin: DeltaKinematics, sample_counts: Sequence[int] = (10_000, 40_000, 160_000),
                       seed: int = DEFAULT_SEED) -> list[VolumeEstimate]:
    """Volume estimates for increasing sample counts (independent seeded draws): the estimates
    agree within their standard errors, which shrink as ``1 / sqrt(n)``."""
    return [estimate_volume(kin, n, seed + i) for i, n in enumerate(sample_counts)]


def plot_workspace(kin: DeltaKinematics, out: str | Path, samples: int = DEFAULT_SAMPLES,
                   seed: int = DEFAULT_SEED, title: str = "") -> VolumeEstimate:
    """Write a PNG of the workspace (matplotlib, Agg): xy slices at four heights, the xz slice
    through the axis (colour = singularity margin) and a 3-D view of joint-space samples.

    Returns:
        the volume estimate printed in the figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = _check_count("samples", samples)
    vol = estimate_volume(kin, n, seed)
    lo, hi = np.array(vol.box_min), np.array(vol.box_max)
    js = sample_joint_space(kin, max(n // 10, 1000), seed)
    z_in = js.position[:, 2]
    z_lo, z_hi = (float(np.min(z_in)), float(np.max(z_in))) if z_in.size else (lo[2], hi[2])
    res = 160

    def margin_on(pts: FloatArray) -> FloatArray:
        m = np.full(pts.shape[0], np.nan)
        ok = workspace_mask(kin, pts)
        idx = np.flatnonzero(ok)
        if idx.size:
            th = kin.inverse(pts[idx])
            kx, kq = kin._conditions_at(th, pts[idx] - kin.tool)
            m[idx] = np.minimum(kx, kq)
        return m

    fig = plt.figure(figsize=(15, 9))
    levels = np.linspace(z_hi, z_lo, 6)[1:5]
    xs = np.linspace(lo[0], hi[0], res)
    ys = np.linspace(lo[1], hi[1], res)
    gx, gy = np.meshgrid(xs, ys)
    image = None
    for i, z in enumerate(levels):
        ax = fig.add_subplot(2, 3, i + 1)
        pts = np.stack((gx.ravel(), gy.ravel(), np.full(gx.size, z)), axis=1)
        image = ax.imshow(margin_on(pts).reshape(gx.shape), origin="lower", vmin=0.0, vmax=1.0,
                          extent=(lo[0], hi[0], lo[1], hi[1]), cmap="viridis")
        ax.set_title(f"xy slice, z = {z:.3f} m")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
    ax = fig.add_subplot(2, 3, 5)
    zs = np.linspace(lo[2], hi[2], res)
    gx2, gz2 = np.meshgrid(xs, zs)
    pts = np.stack((gx2.ravel(), np.full(gx2.size, float(kin.tool[1])), gz2.ravel()), axis=1)
    ax.imshow(margin_on(pts).reshape(gx2.shape), origin="lower", vmin=0.0, vmax=1.0,
              extent=(lo[0], hi[0], lo[2], hi[2]), cmap="viridis")
    ax.set_title("xz slice through the axis")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    ax3 = fig.add_subplot(2, 3, 6, projection="3d")
    show = js.position[:: max(1, js.position.shape[0] // 4000)]
    ax3.scatter(show[:, 0], show[:, 1], show[:, 2], c=show[:, 2], s=1, cmap="plasma")
    ax3.set_title("3-D: FK of uniform joint samples")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    fig.subplots_adjust(left=0.05, right=0.9, wspace=0.3, hspace=0.3)
    if image is not None:
        fig.colorbar(image, cax=fig.add_axes((0.93, 0.15, 0.012, 0.7)),
                     label="singularity margin min(kappa_x, kappa_q)")
    fig.suptitle(f"{title} workspace: {vol.volume_m3 * 1e3:.2f} +/- {vol.stderr_m3 * 1e3:.2f} litres "
                 f"(Monte Carlo, {vol.samples} samples; joint limits, margin >= "
                 f"{kin.limits.min_inverse_condition:g})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return vol


def add_workspace_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``delta workspace`` and ``delta_workspace``."""
    parser.add_argument("--out", required=True, metavar="FILE.png", help="PNG file to write")
    parser.add_argument("--robot", default=None, metavar="FILE|NAME",
                        help="robot description YAML or packaged name (default: thesis_delta)")
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                        help=f"Monte Carlo samples for the volume (default {DEFAULT_SAMPLES})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="random seed")


def run_workspace(args: argparse.Namespace) -> int:
    """Plot the workspace of ``args.robot`` to ``args.out`` and print its volume."""
    robot = load_robot(args.robot)
    kin = DeltaKinematics.from_robot(robot)
    vol = plot_workspace(kin, args.out, samples=args.samples, seed=args.seed, title=robot.name)
    print(f"robot: {robot.name}")
    print(f"volume: {vol.volume_m3:.6g} m^3 +/- {vol.stderr_m3:.2g} m^3 "
          f"({vol.hits} of {vol.samples} samples in a box of "
          f"{np.prod(np.subtract(vol.box_max, vol.box_min)):.4g} m^3)")
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console script ``delta_workspace --out FILE.png [--robot R] [--samples N] [--seed S]``."""
    parser = argparse.ArgumentParser(prog="delta_workspace", description="plot a Delta robot's workspace")
    add_workspace_arguments(parser)
    args = parser.parse_args(argv)
    from delta_description.errors import DeltaError

    try:
        return run_workspace(args)
    except DeltaError as exc:
        print(f"delta_workspace: error: {exc}", file=__import__("sys").stderr)
        return 2


__all__ = [
    "JointSample",
    "VolumeEstimate",
    "add_workspace_arguments",
    "bounding_box",
    "estimate_volume",
    "main",
    "plot_workspace",
    "run_workspace",
    "sample_joint_space",
    "volume_convergence",
    "workspace_mask",
]
