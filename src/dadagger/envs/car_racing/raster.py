"""The numpy renderer of the state image: road tiles, kerbs, wheels and hull as convex polygons at
2x2 sub-pixels, the grass checkerboard analytically, averaged down to Gymnasium's 96x96 camera."""

from __future__ import annotations

import math

import numpy as np
from gymnasium.envs.box2d import car_dynamics as cd
from gymnasium.envs.box2d.car_racing import (
    GRASS_DIM,
    PLAYFIELD,
    SCALE,
    STATE_H,
    STATE_W,
    WINDOW_H,
    WINDOW_W,
    ZOOM,
    CarRacing,
)

from dadagger.envs.car_racing.track import car_frame

# Gymnasium's camera once its zoom-in animation has finished: the car at 3/4 height facing up,
# 16.2 window px per unit in the 1000x800 window squeezed to the 96x96 state image.
ZOOM_PX = ZOOM * SCALE  # window pixels per unit
PX_X, PX_Y = ZOOM_PX * STATE_W / WINDOW_W, ZOOM_PX * STATE_H / WINDOW_H  # state px per unit
CAR_U, CAR_V = STATE_W / 2, STATE_H * 3 / 4  # where the car's centre sits in the state image
VIEW = (-STATE_W / 2 / PX_X, STATE_W / 2 / PX_X, -(STATE_H - CAR_V) / PX_Y, CAR_V / PX_Y)
SUPERSAMPLE = 2
HULL_COLOR = (204, 0, 0)
_CELL_OFFSET = 64  # even, and large enough to keep visible cell indices positive


class FastRenderer:
    """Draw the state image at ``supersample``x resolution with numpy, then area-average it.

    Each sub-pixel gets a label: 0-2 the background classes, then one id per drawn polygon in
    Gymnasium's drawing order (a later polygon covers an earlier one); a colour table turns labels
    into colours packed in one int32 (10 bits a channel: room for the 4 summands of a 2x2 block).
    Skid marks are not drawn (Gymnasium's state image omits them too), nor the wheels' grey
    rotation stripes (under half a pixel).
    """

    def __init__(self, supersample: int = SUPERSAMPLE) -> None:
        if supersample not in (1, 2):
            raise ValueError(f"supersample must be 1 or 2, got {supersample}")
        self.k = supersample
        h, w = STATE_H * supersample, STATE_W * supersample
        # Sub-pixel centres in the car frame: right depends on the column, forward on the row.
        self.col_right = (np.arange(w) + 0.5 - CAR_U * supersample) / (PX_X * supersample)
        self.row_fwd = (CAR_V * supersample - np.arange(h) - 0.5) / (PX_Y * supersample)
        # The camera moves with the hull, so the hull always covers the same sub-pixels.
        label = np.zeros((h, w), dtype=np.int64)
        for poly in (cd.HULL_POLY1, cd.HULL_POLY2, cd.HULL_POLY3, cd.HULL_POLY4):
            local = np.array(poly, dtype=np.float64)[None] * cd.SIZE
            fill_convex(label, self._to_pixels(local, (0.0, 0.0, 0.0)), np.ones(1, np.int64))
        self.hull_pixels = np.flatnonzero(label)
        wheel = np.array([(-1, 1), (1, 1), (1, -1), (-1, -1)], dtype=np.float64)
        self.wheel_local = wheel * (cd.WHEEL_W * cd.SIZE, cd.WHEEL_R * cd.SIZE)

    def set_road(self, road_poly: list) -> None:
        """Take the track's road tiles and kerbs (Gymnasium's ``road_poly``, in drawing order)."""
        self.road_vertices = np.array([poly for poly, _ in road_poly], dtype=np.float64)
        self.road_centres = self.road_vertices.mean(axis=1)
        self.road_colors = [color for _, color in road_poly]  # tiles' arrays change when driven

    def draw_sim(self, sim: CarRacing) -> np.ndarray:
        """The state image of ``sim``'s car now (``set_road`` must have seen this track)."""
        car = sim.car
        if car is None:
            raise ValueError("draw_sim: the simulator has no car before its first reset()")
        hull = car.hull
        wheels = np.array([(*w.position, w.angle) for w in car.wheels])
        return self.draw(sim, (*hull.position, hull.angle), wheels)

    def draw(self, sim: CarRacing, pose: tuple, wheels: np.ndarray) -> np.ndarray:
        """The state image for the hull at ``pose`` (x, y, angle), ``wheels`` (4, 3) likewise."""
        visible = np.flatnonzero(self._visible(pose))
        polys = np.concatenate([self.road_vertices[visible], self._wheel_polys(wheels)])
        label = self._background(pose)
        fill_convex(label, self._to_pixels(polys, pose), np.arange(3, len(polys) + 3))
        label.reshape(-1)[self.hull_pixels] = len(polys) + 3
        colors = [(0, 0, 0), sim.bg_color, sim.grass_color]
        colors += [self.road_colors[i] for i in visible] + [cd.WHEEL_COLOR] * len(wheels)
        return self._downsample(_pack(np.array([*colors, HULL_COLOR], dtype=np.float64))[label])

    def _downsample(self, packed: np.ndarray) -> np.ndarray:
        """Average k x k blocks of packed colours (rounding half up) and unpack them."""
        k, shift = self.k, 2 * (self.k - 1)  # k * k == 1 << shift
        rows = packed.reshape(STATE_H, k, STATE_W * k).sum(axis=1, dtype=np.int32)
        total = sum(rows[:, j::k] for j in range(k)) + (k * k // 2) * ((1 << 20) | (1 << 10) | 1)
        image = np.empty((STATE_H, STATE_W, 3), dtype=np.uint8)
        image[..., 0] = total >> (20 + shift)
        image[..., 1] = (total >> (10 + shift)) & 255
        image[..., 2] = (total >> shift) & 255
        return image

    def _visible(self, pose: tuple) -> np.ndarray:
        right, fwd = car_frame(self.road_centres, pose)
        margin = 8.0  # a tile's largest half-diagonal is ~7 units
        lo_r, hi_r, lo_f, hi_f = VIEW
        in_width = (right > lo_r - margin) & (right < hi_r + margin)
        return in_width & (fwd > lo_f - margin) & (fwd < hi_f + margin)

    def _wheel_polys(self, wheels: np.ndarray) -> np.ndarray:
        c, s = np.cos(wheels[:, 2:3]), np.sin(wheels[:, 2:3])
        lx, ly = self.wheel_local[:, 0], self.wheel_local[:, 1]
        x, y = wheels[:, 0:1] + c * lx - s * ly, wheels[:, 1:2] + s * lx + c * ly
        return np.stack([x, y], axis=-1)

    def _to_pixels(self, polys: np.ndarray, pose: tuple) -> np.ndarray:
        right, fwd = car_frame(polys, pose)
        return np.stack([(CAR_U + right * PX_X) * self.k, (CAR_V - fwd * PX_Y) * self.k], axis=-1)

    def _background(self, pose: tuple) -> np.ndarray:
        """Per sub-pixel: 0 outside the playfield, 1 plain background, 2 grass patch."""
        x, y, angle = pose
        c, s = math.cos(angle), math.sin(angle)
        cell_x = _grass_cells(-s * self.row_fwd, x + c * self.col_right)
        cell_y = _grass_cells(c * self.row_fwd, y + s * self.col_right)
        # Patches sit on cells with both indices even, and tile exactly the playfield.
        label = 2 - ((cell_x | cell_y) & 1)
        if self._near_edge(pose):
            first, end = _CELL_OFFSET - 20, _CELL_OFFSET + 20
            label *= (cell_x >= first) & (cell_x < end) & (cell_y >= first) & (cell_y < end)
        return label

    def _near_edge(self, pose: tuple) -> bool:
        x, y, _ = pose
        reach = math.hypot(max(-VIEW[0], VIEW[1]), max(-VIEW[2], VIEW[3]))
        return max(abs(x), abs(y)) + reach > PLAYFIELD


def _grass_cells(row_term: np.ndarray, col_term: np.ndarray) -> np.ndarray:
    """Grass cell index (offset) per sub-pixel: world coordinate / GRASS_DIM is affine in
    (row, column), so it is an outer sum; truncating a positive float is its floor."""
    rows = (row_term / GRASS_DIM + _CELL_OFFSET).astype(np.float32)
    cols = (col_term / GRASS_DIM).astype(np.float32)
    return (rows[:, None] + cols[None, :]).astype(np.int64)


def _pack(colors: np.ndarray) -> np.ndarray:
    """RGB rows (truncated to int, as Gymnasium draws them) packed as R << 20 | G << 10 | B."""
    rgb = colors.astype(np.int32)
    return (rgb[:, 0] << 20) | (rgb[:, 1] << 10) | rgb[:, 2]


def fill_convex(label: np.ndarray, polys: np.ndarray, ids: np.ndarray) -> None:
    """Paint convex polygons ``polys`` (K, V, 2) in pixel coordinates (x right, y down) into
    ``label`` (H, W) int64: a pixel whose centre lies inside takes the largest covering id."""
    h, w = label.shape
    nxt = polys[:, np.r_[1 : polys.shape[1], 0]]
    dx, dy = nxt[..., 0] - polys[..., 0], nxt[..., 1] - polys[..., 1]
    orient = np.sign(np.sum(polys[..., 0] * nxt[..., 1] - nxt[..., 0] * polys[..., 1], axis=1))
    # Edge half-planes a*x + b*y + c >= 0 hold inside, whatever the winding.
    a, b = -dy * orient[:, None], dx * orient[:, None]
    c = (dy * polys[..., 0] - dx * polys[..., 1]) * orient[:, None]
    row0 = np.clip(np.ceil(polys[..., 1].min(axis=1) - 0.5), 0, h).astype(np.int64)
    row1 = np.clip(np.floor(polys[..., 1].max(axis=1) - 0.5), -1, h - 1).astype(np.int64)
    n_rows = np.maximum(row1 - row0 + 1, 0)
    poly = np.repeat(np.arange(len(polys)), n_rows)
    row = _runs(row0, n_rows)
    ak, rhs = a[poly], -(b[poly] * (row[:, None] + 0.5) + c[poly])  # inside: ak * x >= rhs
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = rhs / ak
    lo = np.where(ak > 0, bound, -np.inf).max(axis=1)
    hi = np.where(ak < 0, bound, np.inf).min(axis=1)
    feasible = np.all((ak != 0) | (rhs <= 0), axis=1) & (orient[poly] != 0)
    col0 = np.clip(np.ceil(lo - 0.5), 0, w).astype(np.int64)
    col1 = np.clip(np.floor(hi - 0.5), -1, w - 1).astype(np.int64)
    span = np.where(feasible, np.maximum(col1 - col0 + 1, 0), 0)
    np.maximum.at(label.reshape(-1), _runs(row * w + col0, span), np.repeat(ids[poly], span))


def _runs(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Concatenated runs ``start[i], start[i] + 1, ...`` of ``count[i]`` integers each."""
    ends = np.cumsum(count)
    return np.repeat(start - (ends - count), count) + np.arange(ends[-1] if len(ends) else 0)
