"""One synthetic scene, from its seed to its files: world, traffic, ego route, lidar sweeps.

A scene is seeded from (synth.seed, split, index) alone, so adding scenes to a split leaves
the existing ones unchanged, and its name (``allogrid.scenes.synth_scene_name``) follows
from the parameters without any data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allogrid.data.synth.agents import simulate
from allogrid.data.synth.lidar import LidarModel, cast
from allogrid.data.synth.traffic import Population, make_population
from allogrid.data.synth.world import AGENT, World, box_corners, make_world

SPLIT_CODE = {"train": 1, "test": 2}
SWEEP_HZ = 20.0
SIM_DT_S = 0.1  # traffic step; sweep poses are interpolated in arc length between steps
# nuScenes LIDAR_TOP mounting: ~0.94 m ahead of the rear axle, 1.84 m up, and its x axis
# turned -90 degrees about z (pointing to the ego's right, y pointing forward)
LIDAR_XYZ_EGO_M = np.array([0.943713, 0.0, 1.84023])
LIDAR_YAW_IN_EGO_RAD = -np.pi / 2


def scene_rng(seed: int, split: str, index: int, stream: int) -> np.random.Generator:
    """Independent streams (world and traffic, lidar noise) per scene."""
    return np.random.default_rng([seed, SPLIT_CODE[split], index, stream])


@dataclass
class SceneSim:
    world: World
    population: Population
    times_s: np.ndarray  # (T,) sweep times from the scene start
    xy_m: np.ndarray  # (T, N, 2) agent reference points (the ego: its rear axle), global
    yaw_rad: np.ndarray  # (T, N)
    speed_mps: np.ndarray  # (T, N)

    @property
    def n_sweeps(self) -> int:
        return len(self.times_s)


def check_params(cfg: dict) -> None:
    """Relations between ``synth`` keys that the schema cannot express."""
    from allogrid.errors import AllogridError

    if cfg["block_min_m"] > cfg["block_max_m"]:
        raise AllogridError(f"synth.block_min_m ({cfg['block_min_m']}) must not exceed synth.block_max_m ({cfg['block_max_m']})")
    if cfg["lidar_elevation_min_deg"] >= cfg["lidar_elevation_max_deg"]:
        raise AllogridError("synth.lidar_elevation_min_deg must be below synth.lidar_elevation_max_deg")
    if cfg["world_size_m"] < cfg["block_max_m"] + 50.0:
        raise AllogridError(
            f"synth.world_size_m ({cfg['world_size_m']}) must hold at least two roads: "
            f"expected >= synth.block_max_m + 50 = {cfg['block_max_m'] + 50.0}"
        )


def simulate_scene(cfg: dict, split: str, index: int) -> SceneSim:
    """World and traffic of scene ``index`` of ``split``; ``cfg`` is the ``synth`` section."""
    from allogrid.data.synth.agents import pose_at

    rng = scene_rng(cfg["seed"], split, index, 0)
    world = make_world(rng, cfg["world_size_m"], cfg)
    duration = float(cfg["duration_s"])
    pop = make_population(world, rng, cfg, duration)
    sim_t, s_hist, v_hist = simulate(pop.agents, duration + SIM_DT_S, SIM_DT_S)
    n_sweeps = int(round(duration * SWEEP_HZ)) + 1  # both ends are keyframes
    times = np.arange(n_sweeps) / SWEEP_HZ
    # linear in time between traffic steps, all agents at once (the steps are uniform)
    pos = np.clip(times / SIM_DT_S, 0, len(sim_t) - 1 - 1e-9)
    i0, w = np.floor(pos).astype(np.int64), (pos - np.floor(pos))[:, None]
    i1 = np.minimum(i0 + 1, len(sim_t) - 1)
    s = (1 - w) * s_hist[i0] + w * s_hist[i1]  # (T, N)
    v = (1 - w) * v_hist[i0] + w * v_hist[i1]
    xy, yaw = pose_at(pop.agents, s.T)  # (N, T, ...)
    return SceneSim(world, pop, times, xy.transpose(1, 0, 2), yaw.T, v)


def ego_pose(sim: SceneSim, k: int) -> tuple[np.ndarray, float]:
    return sim.xy_m[k, 0], float(sim.yaw_rad[k, 0])


def obstacle_segments(sim: SceneSim, k: int, static: tuple) -> tuple[np.ndarray, ...]:
    """Static edges plus the other agents' boxes at sweep ``k``; object id per edge: -1 for
    structure, the agent's index, or n_agents + the parked vehicle's row."""
    sa, sb, sh, skind, sparked = static
    pop = sim.population
    others = np.arange(1, len(pop.kind))
    corners = box_corners(sim.xy_m[k, others], sim.yaw_rad[k, others],
                          pop.agents.length[others], pop.agents.width[others])  # (M, 4, 2)
    a = corners.reshape(-1, 2)
    b = np.roll(corners, -1, axis=1).reshape(-1, 2)
    h = np.repeat(pop.agents.height[others], 4)
    static_obj = np.where(sparked >= 0, len(pop.kind) + sparked, -1)
    obj = np.concatenate([static_obj, np.repeat(others, 4)])
    return (np.concatenate([sa, a]), np.concatenate([sb, b]), np.concatenate([sh, h]),
            np.concatenate([skind, np.full(len(a), AGENT)]), obj)


def sweep_points(sim: SceneSim, k: int, model: LidarModel, static: tuple,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Sweep ``k`` in the lidar frame (N, 5) and, per point, the agent it hit (-1: none)."""
    xy, yaw = ego_pose(sim, k)
    c, s = np.cos(yaw), np.sin(yaw)
    origin = xy + np.array([c * LIDAR_XYZ_EGO_M[0] - s * LIDAR_XYZ_EGO_M[1], s * LIDAR_XYZ_EGO_M[0] + c * LIDAR_XYZ_EGO_M[1]])
    a, b, h, kind, obj = obstacle_segments(sim, k, static)
    return cast(model, origin, LIDAR_XYZ_EGO_M[2], yaw + LIDAR_YAW_IN_EGO_RAD, a, b, h, kind, rng, obj)
