"""The static world of one synthetic scene: a road grid with four-way intersections and
roundabouts, lanes, parking strips and sidewalks, and the static structure beside them
(buildings, walled yards, poles, parked vehicles, roundabout islands), all with heights.

Road cross-section, measured from a road's centre line (right-hand traffic):
one 3.5 m lane per direction, a 2.5 m parking strip, a 3 m sidewalk, then lots.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LANE_OFFSET_M = 1.75  # lane centre from the road's centre line
PARKING_OFFSET_M = 4.75  # parked-car centre from the centre line
CURB_M = 6.0  # drivable half-width (lanes + parking)
SIDEWALK_OFFSET_M = 7.5  # sidewalk centre line (sidewalk spans 6..9 m)
LOT_OFFSET_M = 9.5  # lots (buildings, yards) start here
INTERSECTION_HALF_M = 9.0  # where lanes stop being straight at a four-way intersection
ROUNDABOUT_HALF_M = 16.0  # ... and at a roundabout
RING_RADIUS_M = 9.0  # lane centre of the roundabout ring
ISLAND_RADIUS_M = 5.0

# obstacle kinds, used for lidar intensity and for the preview's colours
BUILDING, WALL, POLE, PARKED, ISLAND, AGENT = range(6)
KIND_NAMES = ("building", "wall", "pole", "parked vehicle", "island", "agent")


@dataclass
class World:
    size_m: float
    road_x_m: np.ndarray  # (I,) x of the north-south roads
    road_y_m: np.ndarray  # (J,) y of the east-west roads
    roundabout: np.ndarray  # (I, J) bool: node (i, j) is a roundabout
    polygons: list[np.ndarray] = field(default_factory=list)  # each (V, 2) global xy, CCW
    heights_m: list[float] = field(default_factory=list)
    kinds: list[int] = field(default_factory=list)
    parked: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # (P, 6): x, y, yaw, length, width, height

    def node_xy(self, i: int, j: int) -> np.ndarray:
        return np.array([self.road_x_m[i], self.road_y_m[j]], dtype=np.float64)

    def node_half(self, i: int, j: int) -> float:
        return ROUNDABOUT_HALF_M if self.roundabout[i, j] else INTERSECTION_HALF_M

    def neighbours(self, i: int, j: int) -> list[tuple[int, int]]:
        ni, nj = self.roundabout.shape
        cand = [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)]
        return [(a, b) for a, b in cand if 0 <= a < ni and 0 <= b < nj]

    def segments(self) -> tuple[np.ndarray, ...]:
        """All polygon edges: start (S, 2), end (S, 2), height (S,), kind (S,), and an
        object label (S,): -1 for structure, the parked vehicle's row in ``parked`` else."""
        if not self.polygons:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        kinds = np.array(self.kinds)
        parked_row = np.where(kinds == PARKED, np.cumsum(kinds == PARKED) - 1, -1)
        sizes = [len(p) for p in self.polygons]
        rep = lambda values: np.repeat(np.asarray(values), sizes)  # noqa: E731
        return (np.concatenate(self.polygons), np.concatenate([np.roll(p, -1, axis=0) for p in self.polygons]),
                rep(self.heights_m), rep(kinds).astype(np.int64), rep(parked_row).astype(np.int64))

    def add(self, poly: np.ndarray, height: float, kind: int) -> None:
        self.polygons.append(np.asarray(poly, dtype=np.float64))
        self.heights_m.append(float(height))
        self.kinds.append(kind)


def box_corners(center_xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (..., 4, 2) of boxes, counter-clockwise, from centre, heading and size."""
    center_xy = np.asarray(center_xy, dtype=np.float64)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    sx = np.array([1, -1, -1, 1]) * (np.asarray(length)[..., None] / 2)
    sy = np.array([1, 1, -1, -1]) * (np.asarray(width)[..., None] / 2)
    return np.stack([center_xy[..., None, 0] + c * sx - s * sy,
                     center_xy[..., None, 1] + s * sx + c * sy], axis=-1)


def _road_positions(rng: np.random.Generator, size_m: float, block_m: tuple[float, float]) -> np.ndarray:
    positions = [rng.uniform(25.0, 45.0)]
    while True:
        nxt = positions[-1] + rng.uniform(*block_m)
        if nxt > size_m - 25.0:
            break
        positions.append(nxt)
    return np.array(positions)


def _fill_block(world: World, rng: np.random.Generator, x0: float, x1: float, y0: float, y1: float,
                yard_prob: float) -> None:
    """Lots in a rectangle: a grid of 1-3 x 1-3 lots with gaps, each a building or a walled yard."""
    if x1 - x0 < 8 or y1 - y0 < 8:
        return
    nx = int(np.clip((x1 - x0) // 25, 1, 3))
    ny = int(np.clip((y1 - y0) // 25, 1, 3))
    xs = np.linspace(x0, x1, nx + 1)
    ys = np.linspace(y0, y1, ny + 1)
    for a in range(nx):
        for b in range(ny):
            gap = rng.uniform(1.0, 4.0, size=4)
            lx0, lx1 = xs[a] + (gap[0] if a else 0.0), xs[a + 1] - (gap[1] if a < nx - 1 else 0.0)
            ly0, ly1 = ys[b] + (gap[2] if b else 0.0), ys[b + 1] - (gap[3] if b < ny - 1 else 0.0)
            if lx1 - lx0 < 4 or ly1 - ly0 < 4:
                continue
            if rng.random() < yard_prob:
                _yard(world, rng, lx0, lx1, ly0, ly1)
            else:
                rect = np.array([[lx0, ly0], [lx1, ly0], [lx1, ly1], [lx0, ly1]])
                world.add(rect, rng.uniform(6.0, 25.0), BUILDING)


def _yard(world: World, rng: np.random.Generator, x0: float, x1: float, y0: float, y1: float) -> None:
    """A walled yard: four thin walls around an open lot, one with a gate, low enough
    (1.2-2.5 m) that the upper lidar beams see over them."""
    t = 0.3
    h = rng.uniform(1.2, 2.5)
    gate_side = rng.integers(4)
    sides = [(x0, x1, y0, y0 + t), (x0, x1, y1 - t, y1), (x0, x0 + t, y0, y1), (x1 - t, x1, y0, y1)]
    for k, (a0, a1, b0, b1) in enumerate(sides):
        pieces = [(a0, a1, b0, b1)]
        if k == gate_side:
            if k < 2:
                mid = (a0 + a1) / 2
                pieces = [(a0, mid - 2.0, b0, b1), (mid + 2.0, a1, b0, b1)]
            else:
                mid = (b0 + b1) / 2
                pieces = [(a0, a1, b0, mid - 2.0), (a0, a1, mid + 2.0, b1)]
        for p0, p1, q0, q1 in pieces:
            if p1 - p0 > 0.1 and q1 - q0 > 0.1:
                world.add(np.array([[p0, q0], [p1, q0], [p1, q1], [p0, q1]]), h, WALL)


def _along_road_slots(world: World, rng: np.random.Generator, spacing_m: float, jitter_m: float,
                      keep_out_m: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Positions along every road edge between nodes: (points (K, 2), heading (2,), right (2,))."""
    slots = []
    for y in world.road_y_m:
        for i in range(len(world.road_x_m) - 1):
            a, b = world.road_x_m[i] + keep_out_m, world.road_x_m[i + 1] - keep_out_m
            slots.append((a, b, np.array([0.0, y]), np.array([1.0, 0.0])))
    for x in world.road_x_m:
        for j in range(len(world.road_y_m) - 1):
            a, b = world.road_y_m[j] + keep_out_m, world.road_y_m[j + 1] - keep_out_m
            slots.append((a, b, np.array([x, 0.0]), np.array([0.0, 1.0])))
    out = []
    for a, b, base, h in slots:
        if b - a < spacing_m:
            continue
        t = np.arange(a, b, spacing_m) + rng.uniform(-jitter_m, jitter_m, size=len(np.arange(a, b, spacing_m)))
        t = t[(t > a) & (t < b)]
        out.append((base + t[:, None] * h, h, np.array([h[1], -h[0]])))
    return out


def make_world(rng: np.random.Generator, size_m: float, cfg: dict) -> World:
    """A seeded world; ``cfg`` is the ``synth`` parameter section."""
    road_x = _road_positions(rng, size_m, (cfg["block_min_m"], cfg["block_max_m"]))
    road_y = _road_positions(rng, size_m, (cfg["block_min_m"], cfg["block_max_m"]))
    interior = np.zeros((len(road_x), len(road_y)), dtype=bool)
    interior[1:-1, 1:-1] = True
    roundabout = interior & (rng.random(interior.shape) < cfg["roundabout_fraction"])
    world = World(size_m, road_x, road_y, roundabout)

    bounds_x = np.concatenate([[0.0], road_x, [size_m]])
    bounds_y = np.concatenate([[0.0], road_y, [size_m]])
    for a in range(len(bounds_x) - 1):
        for b in range(len(bounds_y) - 1):
            x0 = bounds_x[a] + (LOT_OFFSET_M if a > 0 else 0.0)
            x1 = bounds_x[a + 1] - (LOT_OFFSET_M if a < len(bounds_x) - 2 else 0.0)
            y0 = bounds_y[b] + (LOT_OFFSET_M if b > 0 else 0.0)
            y1 = bounds_y[b + 1] - (LOT_OFFSET_M if b < len(bounds_y) - 2 else 0.0)
            _fill_block(world, rng, x0, x1, y0, y1, cfg["yard_fraction"])

    ring = np.linspace(0, 2 * np.pi, 17)[:-1]
    circle = np.stack([np.cos(ring), np.sin(ring)], axis=1)
    for i, j in zip(*np.nonzero(roundabout), strict=True):
        world.add(world.node_xy(i, j) + ISLAND_RADIUS_M * circle, 1.0, ISLAND)

    keep_out = ROUNDABOUT_HALF_M + 4.0
    for pts, _, right in _along_road_slots(world, rng, cfg["pole_spacing_m"], 3.0, keep_out):
        for side in (1.0, -1.0):
            for p in pts + side * 6.4 * right:
                world.add(box_corners(p, 0.0, 0.3, 0.3), rng.uniform(4.0, 8.0), POLE)

    parked = []
    for pts, h, right in _along_road_slots(world, rng, 7.0, 0.5, keep_out):
        for side in (1.0, -1.0):
            take = rng.random(len(pts)) < cfg["parked_fraction"]
            yaw = np.arctan2(h[1], h[0]) + (0.0 if side > 0 else np.pi)
            for p in pts[take] + side * PARKING_OFFSET_M * right:
                length, width = rng.uniform(4.0, 4.9), rng.uniform(1.75, 1.95)
                p = p + rng.normal(0.0, 0.1, size=2)
                height = rng.uniform(1.45, 1.75)
                world.add(box_corners(p, yaw, length, width), height, PARKED)
                parked.append([p[0], p[1], yaw, length, width, height])
    world.parked = np.array(parked, dtype=np.float64).reshape(-1, 6)
    return world


def rasterise(world: World, resolution_m: float) -> np.ndarray:
    """Occupied cells (H, W) of the static structure; row = y index, column = x index.

    A cell is occupied when its centre lies inside an obstacle (all polygons are convex and
    counter-clockwise: inside = left of every edge), and thin objects (poles, walls) narrower
    than a cell still mark the cell their centre stands in.
    """
    n = int(np.ceil(world.size_m / resolution_m))
    occupied = np.zeros((n, n), dtype=bool)
    for poly in world.polygons:
        lo = np.clip(np.floor(poly.min(axis=0) / resolution_m).astype(int), 0, n)
        hi = np.clip(np.ceil(poly.max(axis=0) / resolution_m).astype(int) + 1, 0, n)
        if (hi <= lo).any():
            continue
        cx = (np.arange(lo[0], hi[0]) + 0.5) * resolution_m
        cy = (np.arange(lo[1], hi[1]) + 0.5) * resolution_m
        edge = np.roll(poly, -1, axis=0) - poly  # (V, 2)
        rel_x = cx[None, None, :] - poly[:, 0, None, None]
        rel_y = cy[None, :, None] - poly[:, 1, None, None]
        inside = ((edge[:, 0, None, None] * rel_y - edge[:, 1, None, None] * rel_x) >= 0).all(axis=0)
        occupied[lo[1]:hi[1], lo[0]:hi[0]] |= inside
        centre = np.floor(poly.mean(axis=0) / resolution_m).astype(int)
        if 0 <= centre[1] < n and 0 <= centre[0] < n:
            occupied[centre[1], centre[0]] = True
    return occupied
