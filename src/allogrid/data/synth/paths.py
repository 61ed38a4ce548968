"""Paths that agents follow: lane routes through the road grid (turns at four-way
intersections, counter-clockwise through roundabouts, as in right-hand traffic) and
sidewalk loops around blocks. Every path is resampled at ``STEP_M`` and smoothed, so that
position and heading at any arc length are an array lookup."""

from __future__ import annotations

import numpy as np

from allogrid.data.synth.world import (
    LANE_OFFSET_M,
    RING_RADIUS_M,
    SIDEWALK_OFFSET_M,
    World,
)

STEP_M = 0.5
SMOOTH_M = 6.0  # moving-average window: rounds intersection corners and ring entries
KEEP_RIGHT_M = 0.5  # walkers keep this far right of the sidewalk's (or crosswalk's) centre line
# people standing still: towards the houses, 0.9 m from the house-side walking stream
PED_STAND_INSET_M = 1.4


def _right(h: np.ndarray) -> np.ndarray:
    return np.array([h[1], -h[0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _resample(points: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    points = points[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    grid = np.arange(0.0, s[-1], step)
    return np.stack([np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])], axis=1)


def smooth_path(points: np.ndarray, closed: bool = False) -> np.ndarray:
    """Resample at STEP_M, then a moving average of SMOOTH_M (endpoints held)."""
    pts = _resample(points, STEP_M)
    k = max(int(SMOOTH_M / STEP_M) | 1, 3)
    kernel = np.ones(k) / k
    pad = k // 2
    if closed:
        ext = np.concatenate([pts[-pad:], pts, pts[:pad]])
    else:
        ext = np.concatenate([np.repeat(pts[:1], pad, 0), pts, np.repeat(pts[-1:], pad, 0)])
    out = np.stack([np.convolve(ext[:, 0], kernel, "valid"), np.convolve(ext[:, 1], kernel, "valid")], axis=1)
    return _resample(out, STEP_M)


def _through_node(world: World, node: tuple[int, int], h_in: np.ndarray, h_out: np.ndarray) -> list[np.ndarray]:
    centre = world.node_xy(*node)
    half = world.node_half(*node)
    r_in, r_out = _right(h_in), _right(h_out)
    p_in = centre - h_in * half + LANE_OFFSET_M * r_in
    p_out = centre + h_out * half + LANE_OFFSET_M * r_out
    if not world.roundabout[node]:
        return [p_in, p_out]
    depth = np.sqrt(RING_RADIUS_M**2 - LANE_OFFSET_M**2)
    e = -h_in * depth + LANE_OFFSET_M * r_in
    x = h_out * depth + LANE_OFFSET_M * r_out
    a0, a1 = np.arctan2(e[1], e[0]), np.arctan2(x[1], x[0])
    sweep = (a1 - a0) % (2 * np.pi)
    angles = a0 + np.linspace(0.0, sweep, max(int(sweep * RING_RADIUS_M / 1.0), 2))
    ring = centre + RING_RADIUS_M * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return [p_in, *ring, p_out]


def random_route(world: World, rng: np.random.Generator, min_nodes: int,
                 start: tuple[tuple[int, int], tuple[int, int]] | None = None) -> list[tuple[int, int]]:
    """A walk through the node grid with no U-turns."""
    if start is None:
        ni, nj = world.roundabout.shape
        a = (int(rng.integers(ni)), int(rng.integers(nj)))
        nbrs = world.neighbours(*a)
        b = nbrs[int(rng.integers(len(nbrs)))]
    else:
        a, b = start
    route = [a, b]
    while len(route) < min_nodes:
        nbrs = [n for n in world.neighbours(*route[-1]) if n != route[-2]]
        route.append(nbrs[int(rng.integers(len(nbrs)))])
    return route


def lane_path(world: World, route: list[tuple[int, int]]) -> np.ndarray:
    """The right-hand lane polyline along ``route`` (nodes), smoothed, (P, 2)."""
    first_h = _unit(world.node_xy(*route[1]) - world.node_xy(*route[0]))
    points = [world.node_xy(*route[0]) + world.node_half(*route[0]) * first_h + LANE_OFFSET_M * _right(first_h)]
    for k in range(1, len(route) - 1):
        h_in = _unit(world.node_xy(*route[k]) - world.node_xy(*route[k - 1]))
        h_out = _unit(world.node_xy(*route[k + 1]) - world.node_xy(*route[k]))
        points.extend(_through_node(world, route[k], h_in, h_out))
    last_h = _unit(world.node_xy(*route[-1]) - world.node_xy(*route[-2]))
    points.append(world.node_xy(*route[-1]) - world.node_half(*route[-1]) * last_h + LANE_OFFSET_M * _right(last_h))
    return smooth_path(np.array(points))


def sidewalk_loops(world: World) -> list[np.ndarray]:
    """Closed sidewalk loops (counter-clockwise corners) around each block bounded by roads."""
    loops = []
    for a in range(len(world.road_x_m) - 1):
        for b in range(len(world.road_y_m) - 1):
            x0, x1 = world.road_x_m[a] + SIDEWALK_OFFSET_M, world.road_x_m[a + 1] - SIDEWALK_OFFSET_M
            y0, y1 = world.road_y_m[b] + SIDEWALK_OFFSET_M, world.road_y_m[b + 1] - SIDEWALK_OFFSET_M
            loops.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    return loops


def standing_path(loop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Where someone stands still: a random point on a block's sidewalk, near the houses,
    out of both walking streams (a short path along the sidewalk, for the pose lookup)."""
    centre = loop.mean(axis=0)
    loop = loop - np.sign(loop - centre) * PED_STAND_INSET_M
    pts = smooth_path(np.concatenate([loop, loop[:1]]))
    start = int(rng.integers(max(len(pts) - 10, 1)))
    return pts[start:start + 10]


def route_features(world: World, route: list[tuple[int, int]]) -> tuple[int, bool]:
    """Number of turns and whether the route passes a roundabout (interior nodes only)."""
    turns, roundabout = 0, False
    for k in range(1, len(route) - 1):
        d_in = np.subtract(route[k], route[k - 1])
        d_out = np.subtract(route[k + 1], route[k])
        turns += int(not np.array_equal(d_in, d_out))
        roundabout |= bool(world.roundabout[route[k]])
    return turns, roundabout


def _corner_xy(world: World, corner: tuple[int, int, int, int]) -> np.ndarray:
    i, j, sx, sy = corner
    return world.node_xy(i, j) + SIDEWALK_OFFSET_M * np.array([sx, sy], dtype=np.float64)


def _corner_moves(world: World, corner: tuple[int, int, int, int]) -> tuple[list, list]:
    """Sidewalk corners one step away: along a sidewalk to the next intersection, and
    across a road arm on a crosswalk (four-way intersections only)."""
    i, j, sx, sy = corner
    ni, nj = world.roundabout.shape
    along = []
    if 0 <= i + sx < ni:
        along.append((i + sx, j, -sx, sy))
    if 0 <= j + sy < nj:
        along.append((i, j + sy, sx, -sy))
    across = [] if world.roundabout[i, j] else [(i, j, -sx, sy), (i, j, sx, -sy)]
    return along, across


def _keep_right(points: np.ndarray, offset: float) -> np.ndarray:
    """Shift a polyline ``offset`` to the right of its direction (mitred at the corners)."""
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    right = np.stack([d[:, 1], -d[:, 0]], axis=1)
    normal = np.concatenate([right[:1], right[:-1] + right[1:], right[-1:]])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    cos_half = np.concatenate([[1.0], (normal[1:-1] * right[1:]).sum(1), [1.0]])
    return points + offset * normal / np.maximum(cos_half, 0.5)[:, None]


def sidewalk_walk(world: World, rng: np.random.Generator, length_m: float, crossing_prob: float) -> np.ndarray:
    """A walk along the sidewalks, ``length_m`` long, from a random corner: at each corner on
    along a sidewalk, or with ``crossing_prob`` over a crosswalk (where vehicles and walkers
    meet and give way to each other), never straight back; keeping right."""
    ni, nj = world.roundabout.shape
    corner = (int(rng.integers(ni)), int(rng.integers(nj)), int(rng.choice([-1, 1])), int(rng.choice([-1, 1])))
    route, previous, total = [corner], None, 0.0
    while total < length_m + 20.0:
        along, across = _corner_moves(world, route[-1])
        along = [c for c in along if c != previous] or along
        across = [c for c in across if c != previous]
        options = across if (across and rng.random() < crossing_prob) else (along or across)
        nxt = options[int(rng.integers(len(options)))]
        total += float(np.linalg.norm(_corner_xy(world, nxt) - _corner_xy(world, route[-1])))
        previous = route[-1]
        route.append(nxt)
    points = _keep_right(np.array([_corner_xy(world, c) for c in route]), KEEP_RIGHT_M)
    pts = smooth_path(points)
    start = rng.uniform(0.0, min(20.0, pts.shape[0] * STEP_M / 4))
    return pts[int(start / STEP_M):]
