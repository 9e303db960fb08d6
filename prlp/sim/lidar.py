"""A ray-cast 32-beam spinning LiDAR (HDL-32E-like) against ground, cylinders and boxes.

Rays are cast from the sensor origin in the LiDAR frame (aligned with ``base_link``) against the
ground plane, vertical cylinders (pedestrians, poles) and oriented boxes (parked cars,
buildings), all vectorised in numpy; the nearest hit wins, so point density falls with range
and near objects occlude far ones. Each return gets Gaussian range noise, a random dropout and a
material-dependent intensity. Rays that hit nothing within ``max_range_m`` return no point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GROUND, NOTHING = -1, -2  # hit labels besides object indices


@dataclass(frozen=True)
class LidarModel:
    """Spinning LiDAR parameters.

    Attributes:
        beams: Number of beams (rows).
        min_elevation_deg: Lowest beam elevation (deg); HDL-32E: −30.67.
        max_elevation_deg: Highest beam elevation (deg); HDL-32E: +10.67.
        azimuth_steps: Firings per revolution (1800 = 0.2°: 57,600 rays a sweep).
        max_range_m: Farthest return (m).
        range_noise_m: Standard deviation of the range noise (m).
        dropout: Probability that a return is lost.
        height_m: Sensor height above the ground (m), i.e. its z in ``base_link``.
        elevations_deg: Explicit beam elevations (deg, ``beams`` of them) for sensors whose
            beams are not evenly spaced (:meth:`hdl64e`); None = evenly spaced.
    """

    beams: int = 32
    min_elevation_deg: float = -30.67
    max_elevation_deg: float = 10.67
    azimuth_steps: int = 1800
    max_range_m: float = 80.0
    range_noise_m: float = 0.02
    dropout: float = 0.02
    height_m: float = 1.8
    elevations_deg: tuple[float, ...] | None = None

    def elevations(self) -> np.ndarray:
        """Beam elevations (deg): ``elevations_deg``, else evenly spaced min…max."""
        if self.elevations_deg is not None:
            return np.asarray(self.elevations_deg, dtype=np.float64)
        return np.linspace(self.min_elevation_deg, self.max_elevation_deg, self.beams)

    @staticmethod
    def hdl64e(height_m: float = 1.73) -> LidarModel:
        """A Velodyne HDL-64E at 10 Hz as in KITTI.

        2000 firings a turn (0.18°); upper block +2°…−8.33° in 1/3° steps, lower block
        −8.83°…−24.33° in 1/2° steps.
        """
        upper = np.linspace(2.0, -8.33, 32)
        lower = np.linspace(-8.83, -24.33, 32)
        elev = tuple(float(e) for e in np.sort(np.r_[upper, lower]))
        return LidarModel(
            beams=64,
            min_elevation_deg=elev[0],
            max_elevation_deg=elev[-1],
            azimuth_steps=2000,
            max_range_m=120.0,
            height_m=height_m,
            elevations_deg=elev,
        )

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit ray directions ``(R, 3)`` and their beam (ring) index ``(R,)``."""
        elev = np.radians(self.elevations())
        azim = np.linspace(-np.pi, np.pi, self.azimuth_steps, endpoint=False)
        e, a = np.meshgrid(elev, azim, indexing="ij")
        dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
        ring = np.repeat(np.arange(self.beams, dtype=np.uint16), self.azimuth_steps)
        return dirs.reshape(-1, 3), ring


def _cylinders(
    dirs: np.ndarray, centers: np.ndarray, radii: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> np.ndarray:
    """Ray distances ``(R, K)`` to vertical cylinders (inf where missed); origin at 0."""
    dxy = dirs[:, :2]
    h2 = np.maximum((dxy**2).sum(axis=1), 1e-12)[:, None]
    b = dxy @ centers.T  # (R, K)
    c = (centers**2).sum(axis=1)[None, :] - radii[None, :] ** 2
    disc = b**2 - h2 * c
    hit = disc >= 0
    t = (b - np.sqrt(np.where(hit, disc, 0.0))) / h2
    z = t * dirs[:, 2:3]
    ok = hit & (t > 0) & (z >= z0[None, :]) & (z <= z1[None, :])
    return np.where(ok, t, np.inf)


def _boxes(dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Ray distances ``(R, K)`` to oriented boxes ``(K, 8)``: cx, cy, yaw, l, w, z0, z1, _."""
    cx, cy, yaw, length, width, z0, z1 = (boxes[:, i] for i in range(7))
    c, s = np.cos(yaw), np.sin(yaw)
    # origin and directions in each box frame
    ox = -(c * cx + s * cy)
    oy = -(-s * cx + c * cy)
    dx = dirs[:, :1] * c + dirs[:, 1:2] * s
    dy = -dirs[:, :1] * s + dirs[:, 1:2] * c
    dz = np.broadcast_to(dirs[:, 2:3], dx.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        tmin = np.full(dx.shape, -np.inf)
        tmax = np.full(dx.shape, np.inf)
        for o, d, lo, hi in (
            (ox, dx, -length / 2, length / 2),
            (oy, dy, -width / 2, width / 2),
            (np.zeros_like(ox), dz, z0, z1),
        ):
            t1 = (lo - o) / d
            t2 = (hi - o) / d
            inside = (o >= lo) & (o <= hi)
            parallel = d == 0
            near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
            far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
            tmin = np.maximum(tmin, near)
            tmax = np.minimum(tmax, far)
    ok = (tmax >= tmin) & (tmin > 0)
    return np.where(ok, tmin, np.inf)


def _columns(model: LidarModel, center_az: float, half_width: float) -> np.ndarray:
    """Azimuth column indices covering ``center_az ± half_width`` (wrapping at ±π)."""
    steps = model.azimuth_steps
    if half_width >= np.pi:
        return np.arange(steps)
    res = 2 * np.pi / steps
    lo = int(np.floor((center_az - half_width + np.pi) / res)) - 1
    hi = int(np.ceil((center_az + half_width + np.pi) / res)) + 1
    return np.arange(lo, hi + 1) % steps


def _box_half_width(box: np.ndarray) -> tuple[float, float]:
    """Centre azimuth and angular half-width of a box's footprint seen from the origin."""
    cx, cy, yaw, length, width = box[:5]
    c, s = np.cos(yaw), np.sin(yaw)
    ox, oy = -(c * cx + s * cy), -(-s * cx + c * cy)
    if abs(ox) <= length / 2 and abs(oy) <= width / 2:
        return 0.0, np.pi
    corners = np.array([[sx * length / 2, sy * width / 2] for sx in (-1, 1) for sy in (-1, 1)])
    wx = cx + corners[:, 0] * c - corners[:, 1] * s
    wy = cy + corners[:, 0] * s + corners[:, 1] * c
    center = float(np.arctan2(cy, cx))
    rel = np.angle(np.exp(1j * (np.arctan2(wy, wx) - center)))
    mid = (rel.max() + rel.min()) / 2
    return center + float(mid), float((rel.max() - rel.min()) / 2)


def cast(
    model: LidarModel,
    dirs: np.ndarray,
    cylinders: np.ndarray,
    boxes: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of every ray.

    Each object is intersected only with the rays of the azimuth columns it covers, so the cost
    grows with the objects' angular size, not with their number times the ray count.

    Args:
        model: The LiDAR (its height places the ground plane at ``z = -height_m``).
        dirs: ``(R, 3)`` unit rays in the LiDAR frame, beam-major (from :meth:`LidarModel.rays`).
        cylinders: ``(K, 5)`` ``cx, cy, radius, z0, z1`` in the LiDAR frame.
        boxes: ``(M, 7)`` ``cx, cy, yaw, length, width, z0, z1`` in the LiDAR frame.

    Returns:
        Ranges ``(R,)`` (inf = no return) and labels ``(R,)``: cylinder index ``k``, box index
        ``K + m``, :data:`GROUND` or :data:`NOTHING`.
    """
    with np.errstate(divide="ignore"):
        ground = np.where(dirs[:, 2] < 0, model.height_m / -dirs[:, 2], np.inf)
    best = np.where(ground <= model.max_range_m, ground, np.inf)
    label = np.where(np.isfinite(best), GROUND, NOTHING)
    rows = np.arange(model.beams)[:, None] * model.azimuth_steps
    objects = [("cyl", k, cyl) for k, cyl in enumerate(cylinders)]
    objects += [("box", len(cylinders) + m, box) for m, box in enumerate(boxes)]
    for kind, lab, obj in objects:
        if kind == "cyl":
            d = float(np.hypot(obj[0], obj[1]))
            if d - obj[2] > model.max_range_m:
                continue
            center = float(np.arctan2(obj[1], obj[0]))
            half = np.pi if d <= obj[2] else float(np.arcsin(obj[2] / d))
        else:
            center, half = _box_half_width(obj)
        idx = (rows + _columns(model, center, half)[None, :]).ravel()
        sub = dirs[idx]
        if kind == "cyl":
            dist = _cylinders(sub, obj[None, :2], obj[None, 2], obj[None, 3], obj[None, 4])[:, 0]
        else:
            dist = _boxes(sub, obj[None, :])[:, 0]
        closer = (dist < best[idx]) & (dist <= model.max_range_m)
        best[idx[closer]] = dist[closer]
        label[idx[closer]] = lab
    return best, label


def scan(
    model: LidarModel,
    dirs: np.ndarray,
    ring: np.ndarray,
    cylinders: np.ndarray,
    boxes: np.ndarray,
    intensity_of: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sweep: noisy points with intensity.

    Args:
        model: LiDAR parameters.
        dirs: Ray directions (from :meth:`LidarModel.rays`).
        ring: Beam index per ray.
        cylinders: See :func:`cast`.
        boxes: See :func:`cast`.
        intensity_of: Mean intensity per object label (cylinders then boxes).
        rng: Random generator (noise, dropout).

    Returns:
        Points ``(N, 4)`` float32 ``x, y, z, intensity``, their ring ``(N,)`` and their label
        ``(N,)`` (object index, or :data:`GROUND`).
    """
    rng_, label = cast(model, dirs, cylinders, boxes)
    keep = np.isfinite(rng_) & (rng.random(len(rng_)) >= model.dropout)
    r = rng_[keep] + rng.normal(0.0, model.range_noise_m, size=int(keep.sum()))
    lab = label[keep]
    pts = dirs[keep] * r[:, None]
    base = np.where(
        lab == GROUND, 0.15, intensity_of[np.maximum(lab, 0)] if len(intensity_of) else 0.15
    )
    inten = np.clip(base + rng.normal(0.0, 0.03, size=len(r)), 0.0, 1.0)
    out = np.column_stack([pts, inten]).astype(np.float32)
    return out, ring[keep], lab
