"""A forward pinhole camera: projection of the world and a simple rendering.

The image is sky above the horizon, asphalt below it, boxes (parked cars, buildings) as shaded
faces clipped at the near plane, poles as bars and pedestrians as simple figures (legs, torso,
arms, head) in their own clothing colours, painted far to near so nearer things occlude.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

NEAR = 0.3  # near clipping plane (m)


def _default_k() -> np.ndarray:
    return np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraSpec:
    """Camera intrinsics and mounting.

    Attributes:
        width: Image width (px).
        height: Image height (px).
        k: 3×3 intrinsics (default f = 500 px: a 65° horizontal field of view at 640 px;
            :meth:`kitti` gives KITTI's 1242×375 at 81°, better for replayed KITTI tracks).
        position: Optical centre in ``base_link`` (m).
    """

    width: int = 640
    height: int = 480
    k: np.ndarray = field(default_factory=_default_k)
    position: tuple[float, float, float] = (1.7, 0.0, 1.5)

    @classmethod
    def kitti(cls) -> CameraSpec:
        """A KITTI-like camera: 1242×375, f = 721 px (81° horizontal field of view)."""
        k = np.array([[721.5, 0.0, 621.0], [0.0, 721.5, 187.5], [0.0, 0.0, 1.0]])
        return cls(width=1242, height=375, k=k)

    def to_optical(self, base_xyz: np.ndarray) -> np.ndarray:
        """``(N, 3)`` base-frame points → camera optical frame (x right, y down, z forward)."""
        rel = np.asarray(base_xyz, dtype=float) - np.asarray(self.position)
        return np.column_stack([-rel[:, 1], -rel[:, 2], rel[:, 0]])

    def project(self, optical: np.ndarray) -> np.ndarray:
        """``(N, 3)`` optical-frame points (z > 0) → ``(N, 2)`` pixels."""
        uv = optical @ self.k.T
        return uv[:, :2] / uv[:, 2:3]


def pedestrian_box(
    cam: CameraSpec, base_xy: np.ndarray, radius: float, height: float
) -> tuple[float, float, float, float] | None:
    """Image box ``(x1, y1, x2, y2)`` of a standing pedestrian, clipped; None if not in view."""
    foot = cam.to_optical(np.array([[base_xy[0], base_xy[1], 0.0]]))[0]
    if foot[2] < 0.5:
        return None
    top = cam.to_optical(np.array([[base_xy[0], base_xy[1], height]]))[0]
    (u, v_foot), (_, v_top) = cam.project(np.array([foot, top]))
    half = cam.k[0, 0] * radius / foot[2]
    x1, x2 = max(u - half, 0.0), min(u + half, cam.width - 1.0)
    y1, y2 = max(v_top, 0.0), min(v_foot, cam.height - 1.0)
    if not (0 <= u < cam.width) or x2 <= x1 or y2 <= y1:
        return None
    return float(x1), float(y1), float(x2), float(y2)


@cache
def _background(width: int, height: int, horizon: int) -> np.ndarray:
    """Sky above the horizon row, asphalt below, with gentle vertical gradients (read-only)."""
    rows = np.arange(height)[:, None]
    sky = np.clip(np.array([235, 200, 160]) - rows * 0.15, 0, 255)
    ground = np.clip(np.array([95, 95, 100]) + (rows - horizon) * 0.12, 0, 255)
    img = np.where(rows < horizon, sky, ground)[:, None, :].astype(np.uint8).repeat(width, axis=1)
    img.flags.writeable = False
    return img


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """Sutherland–Hodgman clip of a polygon ``(N, 3)`` (optical frame) against z ≥ NEAR."""
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        a_in, b_in = a[2] >= NEAR, b[2] >= NEAR
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def _box_faces(box: np.ndarray) -> list[np.ndarray]:
    """The 6 faces ``(4, 3)`` of a box ``cx, cy, yaw, l, w, z0, z1`` (base frame)."""
    cx, cy, yaw, length, width, z0, z1 = box[:7]
    c, s = np.cos(yaw), np.sin(yaw)
    corners = []
    for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        lx, ly = sx * length / 2, sy * width / 2
        corners.append((cx + lx * c - ly * s, cy + lx * s + ly * c))
    bottom = [np.array([x, y, z0]) for x, y in corners]
    top = [np.array([x, y, z1]) for x, y in corners]
    faces = [np.array(bottom), np.array(top)]
    for i in range(4):
        j = (i + 1) % 4
        faces.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
    return faces


def render(
    cam: CameraSpec,
    peds: list[tuple[np.ndarray, float, float, tuple[int, int, int]]],
    poles: np.ndarray,
    boxes: list[tuple[np.ndarray, tuple[int, int, int]]],
) -> np.ndarray:
    """Render one BGR image.

    Args:
        cam: The camera.
        peds: ``(base_xy, radius, height, colour)`` per pedestrian.
        poles: ``(K, 5)`` ``x, y, radius, z0, z1`` in the base frame.
        boxes: ``(box (7,), colour)`` with boxes in the base frame.

    Returns:
        ``(H, W, 3)`` uint8 BGR image.
    """
    import cv2

    h, w = cam.height, cam.width
    img = _background(w, h, round(cam.k[1, 2])).copy()  # the camera looks level

    items: list[tuple[float, str, Any]] = []
    for box, colour in boxes:
        if np.hypot(box[0], box[1]) - max(box[3], box[4]) > 150.0:
            continue
        for face in _box_faces(box)[1:]:  # the bottom face is never seen
            opt = cam.to_optical(face)
            if opt[:, 2].max() < NEAR:
                continue
            clipped = _clip_near(opt)
            if len(clipped) >= 3:
                a, b = face[1] - face[0], face[2] - face[0]
                nx, ny, nz = (
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                )
                shade = 0.6 + 0.4 * abs(nx) / (np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-9)
                items.append((float(clipped[:, 2].mean()), "poly", (clipped, colour, shade)))
    for pole in poles:
        opt = cam.to_optical(np.array([[pole[0], pole[1], pole[3]], [pole[0], pole[1], pole[4]]]))
        if opt[0, 2] > NEAR:
            items.append((float(opt[0, 2]), "pole", (opt, pole[2])))
    for xy, radius, height, colour in peds:
        foot = cam.to_optical(np.array([[xy[0], xy[1], 0.0]]))[0]
        if foot[2] > 0.5:
            items.append((float(foot[2]), "ped", (xy, radius, height, colour)))
    items.sort(key=lambda it: -it[0])
    for _, kind, data in items:
        if kind == "poly":
            poly, colour, shade = data
            uv = cam.project(poly)
            pts = np.clip(uv, -4 * w, 4 * w).round().astype(np.int32)
            cv2.fillPoly(img, [pts], tuple(int(c * shade) for c in colour), lineType=cv2.LINE_AA)
        elif kind == "pole":
            opt, radius = data
            (u0, v0), (_, v1) = cam.project(opt)
            half = max(cam.k[0, 0] * radius / opt[0, 2], 1.0)
            cv2.rectangle(
                img, (int(u0 - half), int(v1)), (int(u0 + half), int(v0)), (70, 70, 70), -1
            )
        else:
            _figure(img, cam, *data)
    return img


def _figure(
    img: np.ndarray,
    cam: CameraSpec,
    xy: np.ndarray,
    radius: float,
    height: float,
    colour: tuple[int, int, int],
) -> None:
    """Paint a standing pedestrian: legs, torso, arms and head scaled to its height."""
    import cv2

    def px(z: float, lateral: float = 0.0) -> tuple[int, int]:
        p = cam.to_optical(np.array([[xy[0], xy[1] + lateral, z]]))
        u, v = cam.project(p)[0]
        return round(u), round(v)

    scale = cam.k[0, 0] / max(cam.to_optical(np.array([[xy[0], xy[1], 0.0]]))[0, 2], 0.5)
    thick = max(round(0.12 * scale), 1)
    hip, shoulder = 0.52 * height, 0.8 * height
    trousers = tuple(int(c * 0.5) for c in colour)
    for side in (-1, 1):
        cv2.line(img, px(hip, side * 0.05), px(0.0, side * 0.13), trousers, thick, cv2.LINE_AA)
        cv2.line(img, px(shoulder, side * 0.2), px(hip + 0.05, side * 0.26), colour, thick)
    left, top = px(shoulder, radius * 0.8)
    right, bottom = px(hip, -radius * 0.8)
    cv2.rectangle(img, (min(left, right), top), (max(left, right), bottom), colour, -1)
    hu, hv = px(0.91 * height)
    cv2.circle(img, (hu, hv), max(round(0.1 * scale), 1), (120, 150, 200), -1, cv2.LINE_AA)
