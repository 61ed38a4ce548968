"""Who is on the road: the ego vehicle, cars, buses, cyclists and pedestrians of one scene,
with their sizes, their driving style (IDM parameters) and their paths."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allogrid.data.synth import paths as P
from allogrid.data.synth.agents import Agents, pack_paths
from allogrid.data.synth.world import World

# kind: category, length, width, height, desired speed (ranges), a_max, b_comf, headway, s0,
# lookahead, clearance margin. Sizes and speeds are those of typical urban vehicles and walkers.
KINDS = {
    "car": ("vehicle.car", (4.2, 4.9), (1.75, 2.0), (1.45, 1.75), (8.0, 13.0), 1.5, 2.5, 1.2, 2.0, 40.0, 0.4),
    "bus": ("vehicle.bus.rigid", (10.5, 12.0), (2.5, 2.6), (3.0, 3.4), (7.0, 10.0), 1.0, 2.0, 1.5, 3.0, 45.0, 0.4),
    "cyclist": ("vehicle.bicycle", (1.7, 1.9), (0.6, 0.7), (1.6, 1.8), (4.0, 6.0), 1.0, 2.0, 1.0, 1.5, 20.0, 0.4),
    "pedestrian": ("human.pedestrian.adult", (0.5, 0.7), (0.5, 0.7), (1.6, 1.9), (1.0, 1.6), 0.8, 1.5, 0.8, 0.5, 6.0, 0.1),
}
EGO_SIZE = (4.1, 1.75, 1.6)  # a compact car like nuScenes' Renault Zoe
EGO_A_MAX = 2.0  # the ego drives briskly: it reaches its desired speed within a block
STANDING_FRACTION = 0.15  # pedestrians who stay put (waiting, talking)


@dataclass
class Population:
    agents: Agents
    category: list[str]  # per agent; index 0 is the ego (category "ego")
    kind: list[str]
    route_turns: int  # of the ego route
    route_roundabout: bool


def _road_km(world: World) -> float:
    span_x = world.road_x_m[-1] - world.road_x_m[0]
    span_y = world.road_y_m[-1] - world.road_y_m[0]
    return (len(world.road_x_m) * span_y + len(world.road_y_m) * span_x) / 1000.0


def _ego_route(world: World, rng: np.random.Generator, min_nodes: int) -> tuple[list, int, bool]:
    """A route whose first node, the one a 20 s scene reaches, is a turn, and in half the
    scenes of a world that has roundabouts, a roundabout (else a four-way intersection)."""
    want_roundabout = bool(world.roundabout.any()) and rng.random() < 0.5
    best, best_score = None, -1
    for _ in range(100):
        route = P.random_route(world, rng, min_nodes)
        turns, rb = P.route_features(world, route[:3])
        score = 2 * int(rb == want_roundabout) + int(turns > 0)
        if score > best_score:
            best, best_score = route, score
        if score == 3:
            break
    turns, rb = P.route_features(world, best[:3])
    return best, turns, rb


def make_population(world: World, rng: np.random.Generator, cfg: dict, duration_s: float) -> Population:
    ego_v0 = cfg["ego_speed_mps"]
    min_nodes = int(np.ceil(ego_v0 * duration_s * 1.5 / cfg["block_min_m"])) + 3
    road_km = _road_km(world)
    n_veh = int(round(cfg["vehicles_per_km"] * cfg["agent_density"] * road_km))
    n_ped = int(round(cfg["pedestrians_per_km"] * cfg["agent_density"] * road_km))
    vehicle_kinds = rng.choice(["car", "bus", "cyclist"], size=n_veh, p=[0.81, 0.07, 0.12])
    loops = P.sidewalk_loops(world)

    ego_route, turns, rb = _ego_route(world, rng, min_nodes)
    rows = [dict(kind="ego", category="ego", path=P.lane_path(world, ego_route), s=rng.uniform(0.0, 10.0),
                 length=EGO_SIZE[0], width=EGO_SIZE[1], height=EGO_SIZE[2], v0=ego_v0,
                 params=(EGO_A_MAX,) + KINDS["car"][6:10], margin=KINDS["car"][10], on_foot=False,
                 v=ego_v0 * rng.uniform(0.5, 0.9))]
    placed = {False: [_start_xy(rows[0])], True: []}
    wanted = [(str(k), False) for k in vehicle_kinds] + [("pedestrian", True)] * (n_ped if loops else 0)
    for kind, on_foot in wanted:
        spec = KINDS[kind]
        clearance = 1.5 if on_foot else 14.0
        for _ in range(30):
            standing = on_foot and rng.random() < STANDING_FRACTION
            if not on_foot:
                path = P.lane_path(world, P.random_route(world, rng, min_nodes))
            elif standing:
                path = P.standing_path(loops[int(rng.integers(len(loops)))], rng)
            else:
                path = P.sidewalk_walk(world, rng, 2.0 * duration_s, cfg["crossing_prob"])
            row = dict(kind=kind, category=spec[0], path=path, s=rng.uniform(0.0, 1.0 if on_foot else 40.0),
                       length=rng.uniform(*spec[1]), width=rng.uniform(*spec[2]), height=rng.uniform(*spec[3]),
                       v0=0.0 if standing else rng.uniform(*spec[4]), params=spec[5:10], margin=spec[10],
                       on_foot=on_foot)
            xy = _start_xy(row)
            if all(np.linalg.norm(xy - q) > clearance for q in placed[on_foot]):
                row["v"] = row["v0"] * rng.uniform(0.5, 1.0)
                rows.append(row)
                placed[on_foot].append(xy)
                break

    paths, n_points, curve = pack_paths([r["path"] for r in rows])
    col = lambda key: np.array([r[key] for r in rows], dtype=np.float64)  # noqa: E731
    par = np.array([r["params"] for r in rows], dtype=np.float64)
    standing = col("v0") <= 0.0
    # a standing walker: no urge to move (a tiny a_max keeps the IDM's square root finite)
    a_max = np.where(standing, 1e-3, par[:, 0])
    stop_s, stop_wait = _ego_stop(world, ego_route, rows[0], cfg)
    n = len(rows)
    agents = Agents(
        paths=paths, n_points=n_points, curve_speed=curve,
        length=col("length"), width=col("width"), height=col("height"),
        v0=np.maximum(col("v0"), 0.01), a_max=a_max, b_comf=par[:, 1], headway_s=par[:, 2], s0_m=par[:, 3],
        lookahead_m=par[:, 4], group=np.zeros(len(rows), dtype=np.int64), margin_m=col("margin"),
        s=col("s"), v=col("v"),
        stop_s=np.concatenate([[stop_s], np.full(n - 1, np.inf)]),
        stop_wait_s=np.concatenate([[stop_wait], np.zeros(n - 1)]),
    )
    return Population(agents, [r["category"] for r in rows], [r["kind"] for r in rows], turns, rb)


def _start_xy(row: dict) -> np.ndarray:
    k = int(np.clip(row["s"] / P.STEP_M, 0, len(row["path"]) - 1))
    return row["path"][k]


def _ego_stop(world: World, route: list, ego: dict, cfg: dict) -> tuple[float, float]:
    """A stop line before the first intersection or roundabout of the ego route, so the ego
    stops and starts again (urban nuScenes drives do both)."""
    if cfg["ego_stop_s"] <= 0:
        return np.inf, 0.0
    path = ego["path"]
    for node in route[1:-1]:
        near = np.nonzero(np.linalg.norm(path - world.node_xy(*node), axis=1) < world.node_half(*node) + 3.0)[0]
        if len(near) == 0:
            continue
        stop = int(near[0]) * P.STEP_M + 1.0
        if stop < ego["s"] + 40.0:  # too close to stop comfortably from the start speed
            continue
        return stop, float(cfg["ego_stop_s"])
    return np.inf, 0.0
