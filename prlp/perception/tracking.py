"""Multi-pedestrian tracking: constant-velocity Kalman filters, Hungarian assignment with a gate.

Tracks live in the world (odometry) frame: detections are moved there with the ego pose of
their frame (:func:`to_world`), so a standing pedestrian is static however the ego vehicle
moves and turns, and the constant-velocity model describes walking people, not ego motion.
Without odometry the world frame is the vehicle frame.

A detection that matches no track starts a *tentative* track; it is *confirmed* after
``min_hits`` matched frames (its tentative rows are then emitted too, so the first frames of a
pedestrian are not lost) and dropped at its first miss while tentative. A confirmed track ends
after more than ``max_misses`` consecutive misses. Rows carry the filtered (posterior)
position of every frame where the track was matched; a gap of at most ``max_misses`` frames
that the track survives (a brief occlusion, two people merging into one cluster) is filled
with the predicted positions, source ``"coasted"`` (when ``fill_gaps``), so tracks come at
the sensor rate. A track's trailing misses are never emitted.

*Weak* detections (LiDAR clusters below the pedestrian threshold: sparse, far or half hidden
people) are associated in a second round, ByteTrack-style (Zhang et al., ECCV 2022): after the
detections, the confirmed tracks still unmatched take the weak detections within
``weak_gate_m`` of their prediction (Hungarian), source ``"partial"``. A weak detection never
starts a track, so it can only continue a pedestrian the detector already confirmed.

Detections with source ``"unboxed"`` (LiDAR candidates a camera saw without putting a box on
them, :mod:`prlp.perception.pipeline`) take part in the first association like any detection
and keep a tentative or confirmed track alive, but they do not count towards ``min_hits`` and
an unmatched one starts no track: the camera's veto applies to new objects, not to a pedestrian
whose box the 2-D detector missed in one frame, and an object boxed once by a false 2-D
detection is not confirmed by the frames the camera leaves it unboxed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from prlp.config import TrackerParams

UNBOXED = "unboxed"
"""Source of a detection that may continue a track but never start one (see module doc)."""
WEAK_NOISE_SCALE = 3.0
"""A weak detection's position noise relative to a detection's (a partial cluster's centre is
biased towards its visible side)."""
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class TrackRow:
    """One emitted observation of a confirmed track (world frame).

    Attributes:
        track: Track number (0, 1, ... in order of creation).
        frame: Frame index.
        t: Frame time (s).
        x: Filtered world x (m).
        y: Filtered world y (m).
        source: Source of the detection at this frame (``"lidar"``, ``"fusion"``, ``"camera"``).
    """

    track: int
    frame: int
    t: float
    x: float
    y: float
    source: str


@dataclass
class _Track:
    number: int
    state: np.ndarray  # x, y, vx, vy
    cov: np.ndarray
    hits: int = 1
    misses: int = 0
    confirmed: bool = False
    pending: list[TrackRow] = field(default_factory=list)
    gap: list[TrackRow] = field(default_factory=list)


def to_world(xy: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Vehicle-frame points → world frame for an ego pose ``(x, y, yaw)``."""
    x0, y0, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([x0 + c * xy[:, 0] - s * xy[:, 1], y0 + s * xy[:, 0] + c * xy[:, 1]])


def to_vehicle(xy: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World-frame points → vehicle frame for an ego pose ``(x, y, yaw)`` (inverse of to_world)."""
    x0, y0, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    dx, dy = xy[:, 0] - x0, xy[:, 1] - y0
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


class PedestrianTracker:
    """Constant-velocity Kalman tracker with gated Hungarian assignment.

    Args:
        params: Tracker parameters (gate, birth/death, noise).

    Attributes:
        n_tracks_: Number of tracks created so far (tentative ones included).
    """

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self._tracks: list[_Track] = []
        self._t: float | None = None
        self.n_tracks_ = 0

    def step(
        self,
        frame: int,
        t: float,
        xy: np.ndarray,
        sources: np.ndarray | list[str],
        weak: np.ndarray | None = None,
    ) -> list[TrackRow]:
        """Advance to time ``t`` and absorb one frame's detections.

        Args:
            frame: Frame index.
            t: Frame time (s), non-decreasing.
            xy: ``(K, 2)`` detections in the world frame (m).
            sources: ``(K,)`` source label of each detection.
            weak: ``(W, 2)`` weak detections in the world frame (m): they only continue
                confirmed tracks the detections left unmatched (source ``"partial"``).

        Returns:
            Rows emitted at this step: the matched confirmed tracks, plus the back-filled rows
            of tracks confirmed now.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        for track in self._tracks:
            self._predict(track, dt)
        pairs, unmatched = self._assign(xy)
        labels = [str(s) for s in sources]
        if weak is not None and len(weak) and self.params.weak_gate_m > 0:
            taken = {ti for ti, _ in pairs}
            free = [ti for ti, tr in enumerate(self._tracks) if tr.confirmed and ti not in taken]
            weak = np.asarray(weak, dtype=np.float64).reshape(-1, 2)
            taken_weak = self._assign_weak(free, weak)
            pairs += [(ti, len(xy) + j) for j, (ti, _) in enumerate(taken_weak)]
            xy = np.vstack([xy, weak[[wi for _, wi in taken_weak]].reshape(-1, 2)])
            labels += ["partial"] * len(taken_weak)
        out: list[TrackRow] = []
        matched = set()
        for ti, di in pairs:
            track = self._tracks[ti]
            matched.add(ti)
            self._update(track, xy[di], WEAK_NOISE_SCALE if labels[di] == "partial" else 1.0)
            if labels[di] != UNBOXED:
                track.hits += 1
            track.misses = 0
            x, y = float(track.state[0]), float(track.state[1])
            row = TrackRow(track.number, frame, t, x, y, labels[di])
            if track.confirmed:
                if self.params.fill_gaps:
                    out.extend(track.gap)
                track.gap = []
                out.append(row)
            else:
                track.pending.append(row)
                if track.hits >= self.params.min_hits:
                    track.confirmed = True
                    out.extend(track.pending)
                    track.pending = []
        survivors = []
        for ti, track in enumerate(self._tracks):
            if ti not in matched:
                track.misses += 1
                if not track.confirmed or track.misses > self.params.max_misses:
                    continue
                x, y = map(float, track.state[:2])
                track.gap.append(TrackRow(track.number, frame, t, x, y, "coasted"))
            survivors.append(track)
        self._tracks = survivors
        for di in unmatched:
            if labels[di] == UNBOXED:
                continue
            self._tracks.append(self._birth(frame, t, xy[di], labels[di]))
            if self.params.min_hits <= 1:
                track = self._tracks[-1]
                track.confirmed = True
                out.extend(track.pending)
                track.pending = []
        return out

    def _birth(self, frame: int, t: float, xy: np.ndarray, source: str) -> _Track:
        r2 = self.params.measurement_noise_m**2
        v2 = self.params.initial_speed_sigma**2
        track = _Track(
            number=self.n_tracks_,
            state=np.array([xy[0], xy[1], 0.0, 0.0]),
            cov=np.diag([r2, r2, v2, v2]),
        )
        track.pending.append(TrackRow(track.number, frame, t, float(xy[0]), float(xy[1]), source))
        self.n_tracks_ += 1
        return track

    def _predict(self, track: _Track, dt: float) -> None:
        if dt <= 0:
            return
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        q = self.params.process_noise**2
        q11, q12, q22 = dt**4 / 4 * q, dt**3 / 2 * q, dt**2 * q
        qm = np.array([[q11, 0, q12, 0], [0, q11, 0, q12], [q12, 0, q22, 0], [0, q12, 0, q22]])
        track.state = f @ track.state
        track.cov = f @ track.cov @ f.T + qm

    def _update(self, track: _Track, z: np.ndarray, noise_scale: float = 1.0) -> None:
        r = np.eye(2) * (noise_scale * self.params.measurement_noise_m) ** 2
        s = _H @ track.cov @ _H.T + r
        gain = track.cov @ _H.T @ np.linalg.inv(s)
        track.state = track.state + gain @ (z - track.state[:2])
        track.cov = (np.eye(4) - gain @ _H) @ track.cov

    def _assign_weak(self, free: list[int], weak: np.ndarray) -> list[tuple[int, int]]:
        """Hungarian pairs ``(track index, weak index)`` of the ``free`` tracks, within the gate."""
        if not free:
            return []
        pred = np.array([self._tracks[ti].state[:2] for ti in free])
        cost = np.linalg.norm(pred[:, None, :] - weak[None, :, :], axis=2)
        gate = self.params.weak_gate_m
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, 1e6))
        return [
            (free[int(r)], int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= gate
        ]

    def _assign(self, xy: np.ndarray) -> tuple[list[tuple[int, int]], list[int]]:
        if not self._tracks or len(xy) == 0:
            return [], list(range(len(xy)))
        pred = np.array([tr.state[:2] for tr in self._tracks])
        cost = np.linalg.norm(pred[:, None, :] - xy[None, :, :], axis=2)
        gate = self.params.gate_m
        big = 1e6
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
        pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= gate]
        taken = {c for _, c in pairs}
        return pairs, [d for d in range(len(xy)) if d not in taken]
