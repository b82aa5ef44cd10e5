"""Track geometry: the centre line of one generated track, and the privileged record
``info["expert_input"]`` that the expert steers from (laid out as ``EXPERT_INPUT_FIELDS``)."""

from __future__ import annotations

import math

import numpy as np

EXPERT_INPUT_FIELDS: tuple[str, ...] = (
    "cross_track",  # signed distance to the centre line, + = car left of it (units)
    "heading_error",  # car heading minus track heading, + = car points left of the track (rad)
    "cross_track_rate",  # d/dt of cross_track (units/s)
    "heading_error_rate",  # d/dt of heading_error: yaw rate minus the track's turn rate (rad/s)
    "speed",  # |velocity| (units/s)
    "slip_right",  # velocity component along the car's right axis (units/s)
    "curvature",  # track curvature at the car, + = bends right (1/unit)
    "curvature_ahead",  # mean curvature over the next 15 units (1/unit)
    "wheel_angle",  # front wheel angle, + = steered right (rad)
    *(f"ahead{d}_{axis}" for d in (5, 10, 15, 20) for axis in ("right", "fwd")),
)
"""Names of ``info["expert_input"]``; ``aheadD_right/fwd``: the centre-line point D units ahead
of the car's nearest point, in the car's frame (right, forward). Signs are "steer right"
positive throughout, so a stateless expert computes its steering from one record."""

LOOKAHEAD = (5.0, 10.0, 15.0, 20.0)
CURVATURE_SPAN = 1.75  # curvature: heading change over +-this many units of arc


class CentreLine:
    """The closed centre line of one track: nearest point, headings and points ahead.

    Examples:
        >>> square = CentreLine(np.array([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]))
        >>> square.length, square.nearest(np.array([5.0, 1.0]))
        (40.0, (5.0, 1.0))
    """

    def __init__(self, points: np.ndarray) -> None:
        self.points = points
        self.seg = np.roll(points, -1, axis=0) - points
        self.seg_len2 = np.sum(self.seg**2, axis=1)
        lengths = np.sqrt(self.seg_len2)
        self.s = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        self.length = float(lengths.sum())
        heading = np.arctan2(-self.seg[:, 0], self.seg[:, 1])  # heading h: forward (-sin h, cos h)
        self.mid_s = self.s + lengths / 2
        self.cos_h, self.sin_h = np.cos(heading), np.sin(heading)

    def heading(self, s: np.ndarray) -> list[float]:
        """Track heading at arc lengths ``s``, interpolated between segment midpoints."""
        c = np.interp(s, self.mid_s, self.cos_h, period=self.length)
        sn = np.interp(s, self.mid_s, self.sin_h, period=self.length)
        return np.arctan2(sn, c).tolist()

    def position(self, s: np.ndarray) -> np.ndarray:
        x = np.interp(s, self.s, self.points[:, 0], period=self.length)
        y = np.interp(s, self.s, self.points[:, 1], period=self.length)
        return np.stack([x, y], axis=-1)

    def nearest(self, p: np.ndarray) -> tuple[float, float]:
        """Arc length of the nearest centre-line point and the distance to it."""
        t = np.clip(np.sum((p - self.points) * self.seg, axis=1) / self.seg_len2, 0.0, 1.0)
        d2 = np.sum((self.points + t[:, None] * self.seg - p) ** 2, axis=1)
        i = int(np.argmin(d2))
        return float(self.s[i] + t[i] * math.sqrt(self.seg_len2[i])), math.sqrt(d2[i])

    def curvature(self, s: float) -> float:
        """Curvature at arc length ``s``, + = bends right (1/unit)."""
        h_back, h_fwd = self.heading(np.array([s - CURVATURE_SPAN, s + CURVATURE_SPAN]))
        return -wrap_angle(h_fwd - h_back) / (2 * CURVATURE_SPAN)

    def record(self, pose: tuple, velocity: tuple, wheel_angle: float) -> np.ndarray:
        """``EXPERT_INPUT_FIELDS`` for a car at ``pose`` (x, y, angle) with ``velocity``
        (vx, vy, yaw rate) and front wheels at ``wheel_angle``."""
        x, y, angle = pose
        vx, vy, yaw_rate = velocity
        s0, dist = self.nearest(np.array([x, y]))
        ds = CURVATURE_SPAN
        h_back, h0, h_fwd, h_ahead = self.heading(np.array([s0 - ds, s0, s0 + ds, s0 + 15.0]))
        curvature = -wrap_angle(h_fwd - h_back) / (2 * ds)
        c0, s0_ = math.cos(h0), math.sin(h0)  # track right (c0, s0_), forward (-s0_, c0)
        points = self.position(s0 + np.array((0.0, *LOOKAHEAD)))  # nearest, then ahead
        side = (points[0, 0] - x) * c0 + (points[0, 1] - y) * s0_
        ahead_right, ahead_fwd = car_frame(points[1:], pose)
        c, s = math.cos(angle), math.sin(angle)
        head = [
            math.copysign(dist, side),  # centre line to the car's right: car is left of it
            wrap_angle(angle - h0),
            -(vx * c0 + vy * s0_),
            yaw_rate + (-vx * s0_ + vy * c0) * curvature,
            math.hypot(vx, vy),
            vx * c + vy * s,
            curvature,
            -wrap_angle(h_ahead - h0) / 15.0,
            wheel_angle,
        ]
        ahead = np.stack([ahead_right, ahead_fwd], axis=1).reshape(-1)
        return np.concatenate([head, ahead]).astype(np.float32)


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def car_frame(points: np.ndarray, pose: tuple) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 2) in the car's frame: (right, forward) components."""
    x, y, angle = pose
    dx, dy = points[..., 0] - x, points[..., 1] - y
    c, s = math.cos(angle), math.sin(angle)
    return c * dx + s * dy, -s * dx + c * dy
