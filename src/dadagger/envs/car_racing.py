"""Car Racing with steering-only actions, a fast numpy renderer and a privileged expert record.

Gymnasium's ``CarRacing`` supplies the physics, tracks, tiles and rewards unchanged.

Design (every default is a constructor keyword of ``CarRacingSteer``):

- Action: ``Box(-1, 1, (1,))``, the steering command (``> 0`` steers right). Gas and brake come
  from a fixed proportional speed holder that is part of the environment: it holds
  ``target_speed=30`` units/s, the authors' value, which the car can hold through the
  sharpest generated bends (Gymnasium's tightest radius is ~11 units), so a lap is a pure
  steering problem. Gas (0.05 per unit/s of error) is capped at 0.2: it still reaches 29
  units/s in 57 steps, where full gas spins the rear wheels (27 units/s of wheel slip against
  4) to save 26 steps; brake (same gain) only above target + 2 units/s.
- Step limit: a lap is 945-1,170 units, i.e. 32-40 s = 1,600-2,000 steps at 30 units/s and
  50 FPS, so Gymnasium's 1,000-step limit is replaced by ``max_steps=3000`` (``truncated``;
  counted in physics steps).
- ``action_repeat=k`` applies each steering command for k physics steps (speed holding still
  runs every step; the episode ends at the first step that ends it) and draws one frame at the
  end: a lap becomes ~1,764/k decisions. ``obs_size`` (a divisor of 96) area-averages the
  96x96 image down, e.g. to 48x48. The presets say which they use; the defaults are k=1, 96.
- Episode end (``info["termination"]``, ``info["is_success"]`` only at the end; every step's
  ``info["progress"]`` is the fraction of tiles visited):
  ``lap_complete`` (Gymnasium's rule: back on tile 0 after visiting ``lap_complete_percent``
  of the tiles; the only success), ``off_playfield`` (Gymnasium's -100), ``off_track`` (car
  centre more than ``max_cross_track=10`` units from the centre line, the authors' threshold:
  the road's half-width is 6.67, so 10 leaves 3.3 units, ~1.4 car widths, of grass to recover
  on; no extra penalty; ``None`` disables it), ``time_limit`` (truncated at ``max_steps``).
- Observation: the 96x96x3 uint8 state image with Gymnasium's camera (car at 3/4 height facing
  up, zoom 16.2 px/unit in the 1000x800 window squeezed to 96x96) but, as in the authors' code,
  without the first-second zoom-in animation (those frames never recur later in an episode) and
  without the indicator bar and score digits (the bar shows the current steering angle and
  yaw rate, a shortcut a cloned policy could copy instead of reading the road).
- ``renderer="fast"`` rasterises only the visible road tiles, kerbs, wheels and hull at 2x2
  sub-pixels with numpy half-plane scanlines and averages them (Gymnasium's smoothscale is an
  area average too); the background grass checkerboard is evaluated analytically per
  sub-pixel. Skid marks are not drawn (Gymnasium's state image omits them too) and the wheels'
  grey rotation stripes are left out (under half a pixel). ``renderer="gymnasium"`` draws the
  same camera with Gymnasium's own pygame code, for comparison.
- ``info["expert_input"]`` (reset and every step): float32 vector laid out as
  ``EXPERT_INPUT_FIELDS``; signs are "steer right" positive throughout, so a stateless expert
  computes its steering from one record.

Measured on this machine (2 cores shared with other jobs, so the best of 5 interleaved rounds;
a throwaway script, not in the repo): ``CarRacingSteer`` driven by ``CarRacingPID`` from reset
seed 1000 (500 steps) runs at 1,148-1,205 steps/s with the fast renderer and 178-180 with
``renderer="gymnasium"``; Gymnasium's own ``CarRacing`` (v3: zoom-in and bar; 200 steps of
gas) at 146-157 steps/s, so ~7.7x. Physics and the expert record alone take ~0.25 ms a step,
the fast frame ~0.5 ms. Both renderers on the same states (as in ``tests/test_car_racing.py``:
noisy expert driving, 16 frames of seeds 1000-1001): >= 99.3% of pixels in the same colour
class (road / grass / red / white / black); mean absolute difference 2.15 levels, ~1.96 of
which is pygame's smoothscale darkening every colour by ~2.
Expert ``CarRacingPID`` on reset seeds 1000-1019 with the defaults (``make_env(
"dadagger/CarRacing-v0")``, one episode per seed, acting ``expert(info["expert_input"][None])[0]``
until it ends): 20/20 laps, return 823.6 +- 14.0 (std), 1,764 steps per lap (1,557-2,140).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.box2d import car_dynamics as cd
from gymnasium.envs.box2d.car_racing import (
    FPS,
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
of the car's nearest point, in the car's frame (right, forward)."""

LOOKAHEAD = (5.0, 10.0, 15.0, 20.0)
ZOOM_PX = ZOOM * SCALE  # window pixels per unit once Gymnasium's zoom animation has finished
PX_X, PX_Y = ZOOM_PX * STATE_W / WINDOW_W, ZOOM_PX * STATE_H / WINDOW_H  # state px per unit
CAR_U, CAR_V = STATE_W / 2, STATE_H * 3 / 4  # where the car's centre sits in the state image
VIEW = (-STATE_W / 2 / PX_X, STATE_W / 2 / PX_X, -(STATE_H - CAR_V) / PX_Y, CAR_V / PX_Y)
SUPERSAMPLE = 2
HULL_COLOR = (204, 0, 0)


class _Simulator(CarRacing):
    """Gymnasium's CarRacing without its per-step frame: ``CarRacingSteer`` draws its own."""

    def _render(self, mode: str) -> None:
        return None


class CarRacingSteer(gym.Env):
    """Steering-only Car Racing on Gymnasium's simulator; see the module docstring.

    Examples:
        >>> env = CarRacingSteer()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, info["expert_input"].shape
        ((96, 96, 3), (17,))
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        *,
        renderer: str = "fast",
        target_speed: float = 30.0,
        max_steps: int = 3000,
        max_cross_track: float | None = 10.0,
        lap_complete_percent: float = 0.95,
        action_repeat: int = 1,
        obs_size: int = STATE_W,
        render_mode: str | None = None,
    ) -> None:
        _check_renderer(renderer)
        if max_steps < 1:
            raise ValueError(f"max_steps must be positive, got {max_steps}")
        if action_repeat < 1 or obs_size < 1 or STATE_W % obs_size:
            raise ValueError(f"need action_repeat >= 1 and obs_size dividing {STATE_W}, got "
                             f"{action_repeat} and {obs_size}")
        self.action_repeat, self.obs_size = action_repeat, obs_size
        self.renderer = renderer
        self.target_speed = target_speed
        self.max_steps = max_steps
        self.max_cross_track = max_cross_track
        self.render_mode = render_mode
        self.sim = _Simulator(lap_complete_percent=lap_complete_percent)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(0, 255, shape=(obs_size, obs_size, 3), dtype=np.uint8)
        self._raster = _FastRenderer(SUPERSAMPLE)
        self._obs: np.ndarray | None = None

    @property
    def car(self) -> cd.Car:
        return self.sim.car

    @property
    def track(self) -> list[tuple[float, float, float, float]]:
        return self.sim.track

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.sim.reset(seed=seed, options=options)
        self._centre = _CentreLine(np.array(self.sim.track)[:, 2:4])
        self._raster.set_road(self.sim.road_poly)
        self._n_steps = 0
        record, _ = self._expert_input()
        self._obs = self._observe()
        return self._obs, {"expert_input": record}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        steer = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        total = 0.0
        for _ in range(self.action_repeat):  # the frame is drawn once, after the last repeat
            gas, brake = self._hold_speed()
            _, reward, terminated, _, sim_info = self.sim.step(np.array([steer, gas, brake]))
            total += float(reward)
            self._n_steps += 1
            record, cross_track = self._expert_input()
            reason = self._termination(terminated, sim_info, cross_track)
            if reason is not None:
                break
        info: dict = {"expert_input": record, "progress": self._progress()}
        if reason is not None:
            info["termination"] = reason
            info["is_success"] = reason == "lap_complete"
        self._obs = self._observe()
        truncated = reason == "time_limit"
        return self._obs, total, reason is not None and not truncated, truncated, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the current state image (the observation), else nothing."""
        if self.render_mode != "rgb_array" or self._obs is None:
            return None
        return self._obs.copy()

    def close(self) -> None:
        self.sim.close()

    def _observe(self) -> np.ndarray:
        frame = self.frame()
        f = STATE_W // self.obs_size
        if f == 1:
            return frame
        blocks = frame.reshape(self.obs_size, f, self.obs_size, f, 3).mean(axis=(1, 3))
        return np.rint(blocks).astype(np.uint8)  # area average, like Gymnasium's own downscale

    def frame(self, renderer: str | None = None) -> np.ndarray:
        """The current state image drawn by ``renderer`` (default: this env's)."""
        renderer = renderer or self.renderer
        _check_renderer(renderer)
        if renderer == "gymnasium":
            return _gymnasium_frame(self.sim)
        hull = self.sim.car.hull
        wheels = np.array([(*w.position, w.angle) for w in self.sim.car.wheels])
        return self._raster.draw(self.sim, (*hull.position, hull.angle), wheels)

    def _hold_speed(self) -> tuple[float, float]:
        """Proportional gas below the target speed, brake above it (with a 2 units/s band)."""
        error = self.target_speed - self._speed()
        gas = float(np.clip(0.05 * error, 0.0, 0.2))
        brake = float(np.clip(-0.05 * (error + 2.0), 0.0, 0.5))
        return gas, brake

    def _speed(self) -> float:
        vx, vy = self.sim.car.hull.linearVelocity
        return math.hypot(vx, vy)

    def _progress(self) -> float:
        return self.sim.tile_visited_count / len(self.sim.track)

    def _termination(self, terminated: bool, sim_info: dict, cross_track: float) -> str | None:
        if terminated:
            return "lap_complete" if sim_info.get("lap_finished") else "off_playfield"
        if self.max_cross_track is not None and abs(cross_track) > self.max_cross_track:
            return "off_track"
        if self._n_steps >= self.max_steps:
            return "time_limit"
        return None

    def _expert_input(self) -> tuple[np.ndarray, float]:
        hull = self.sim.car.hull
        pose = (hull.position[0], hull.position[1], hull.angle)
        velocity = (hull.linearVelocity[0], hull.linearVelocity[1], hull.angularVelocity)
        wheel_angle = -self.sim.car.wheels[0].joint.angle
        record = self._centre.record(pose, velocity, wheel_angle)
        return record, float(record[0])


def _check_renderer(renderer: str) -> None:
    if renderer not in ("fast", "gymnasium"):
        raise ValueError(f"renderer must be 'fast' or 'gymnasium', got {renderer!r}")


class _CentreLine:
    """The closed centre line of one track: nearest point, headings and points ahead."""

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

    def record(self, pose: tuple, velocity: tuple, wheel_angle: float) -> np.ndarray:
        """``EXPERT_INPUT_FIELDS`` for a car at ``pose`` (x, y, angle) with ``velocity``
        (vx, vy, yaw rate) and front wheels at ``wheel_angle``."""
        x, y, angle = pose
        vx, vy, yaw_rate = velocity
        s0, dist = self.nearest(np.array([x, y]))
        ds = 1.75
        h_back, h0, h_fwd, h_ahead = self.heading(np.array([s0 - ds, s0, s0 + ds, s0 + 15.0]))
        curvature = -_wrap(h_fwd - h_back) / (2 * ds)
        c0, s0_ = math.cos(h0), math.sin(h0)  # track right (c0, s0_), forward (-s0_, c0)
        points = self.position(s0 + np.array((0.0, *LOOKAHEAD)))  # nearest, then ahead
        side = (points[0, 0] - x) * c0 + (points[0, 1] - y) * s0_
        ahead_right, ahead_fwd = _car_frame(points[1:], pose)
        c, s = math.cos(angle), math.sin(angle)
        head = [
            math.copysign(dist, side),  # centre line to the car's right: car is left of it
            _wrap(angle - h0),
            -(vx * c0 + vy * s0_),
            yaw_rate + (-vx * s0_ + vy * c0) * curvature,
            math.hypot(vx, vy),
            vx * c + vy * s,
            curvature,
            -_wrap(h_ahead - h0) / 15.0,
            wheel_angle,
        ]
        ahead = np.stack([ahead_right, ahead_fwd], axis=1).reshape(-1)
        return np.concatenate([head, ahead]).astype(np.float32)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class _FastRenderer:
    """Draw the state image at ``supersample``x resolution with numpy, then area-average it.

    Each sub-pixel gets a label: 0-2 the background classes, then one id per drawn polygon in
    Gymnasium's drawing order (a later polygon covers an earlier one); a colour table turns labels
    into colours packed in one int32 (10 bits a channel: room for the 4 summands of a 2x2 block).
    """

    def __init__(self, supersample: int) -> None:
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
            _fill_convex(label, self._to_pixels(local, (0.0, 0.0, 0.0)), np.ones(1, np.int64))
        self.hull_pixels = np.flatnonzero(label)
        wheel = np.array([(-1, 1), (1, 1), (1, -1), (-1, -1)], dtype=np.float64)
        self.wheel_local = wheel * (cd.WHEEL_W * cd.SIZE, cd.WHEEL_R * cd.SIZE)

    def set_road(self, road_poly: list) -> None:
        """Take the track's road tiles and kerbs (Gymnasium's ``road_poly``, in drawing order)."""
        self.road_vertices = np.array([poly for poly, _ in road_poly], dtype=np.float64)
        self.road_centres = self.road_vertices.mean(axis=1)
        self.road_colors = [color for _, color in road_poly]  # tiles' arrays change when driven

    def draw(self, sim: CarRacing, pose: tuple, wheels: np.ndarray) -> np.ndarray:
        """The state image for the hull at ``pose`` (x, y, angle), ``wheels`` (4, 3) likewise."""
        visible = np.flatnonzero(self._visible(pose))
        polys = np.concatenate([self.road_vertices[visible], self._wheel_polys(wheels)])
        label = self._background(pose)
        _fill_convex(label, self._to_pixels(polys, pose), np.arange(3, len(polys) + 3))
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
        right, fwd = _car_frame(self.road_centres, pose)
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
        right, fwd = _car_frame(polys, pose)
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


_CELL_OFFSET = 64  # even, and large enough to keep visible cell indices positive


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


def _car_frame(points: np.ndarray, pose: tuple) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., 2) in the car's frame: (right, forward) components."""
    x, y, angle = pose
    dx, dy = points[..., 0] - x, points[..., 1] - y
    c, s = math.cos(angle), math.sin(angle)
    return c * dx + s * dy, -s * dx + c * dy


def _fill_convex(label: np.ndarray, polys: np.ndarray, ids: np.ndarray) -> None:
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


def _gymnasium_frame(sim: CarRacing) -> np.ndarray:
    """Gymnasium's own drawing code for the state image, with our camera (no zoom-in, no bar)."""
    import pygame

    hull = sim.car.hull
    angle = -hull.angle
    scroll = pygame.math.Vector2(-hull.position[0] * ZOOM_PX, -hull.position[1] * ZOOM_PX)
    scroll = scroll.rotate_rad(angle)
    translation = (WINDOW_W / 2 + scroll[0], WINDOW_H / 4 + scroll[1])
    sim.surf = pygame.Surface((WINDOW_W, WINDOW_H))
    sim._render_road(ZOOM_PX, translation, angle)
    sim.car.draw(sim.surf, ZOOM_PX, translation, angle, False)
    surf = pygame.transform.flip(sim.surf, False, True)
    return sim._create_image_array(surf, (STATE_W, STATE_H))
