"""A top view of one synthetic scene, so a person can see what was generated: roads and
sidewalks, static structure by kind, the ego's path, every agent's box at one instant and
the lidar sweep taken then (in the global frame, coloured by height)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

KIND_COLOURS = ("#8c8c8c", "#b5651d", "#303030", "#9fb3c8", "#6b8e23")  # building wall pole parked island
AGENT_COLOURS = {"ego": "#d62728", "car": "#1f77b4", "bus": "#9467bd", "cyclist": "#ff7f0e", "pedestrian": "#2ca02c"}


def _parse_scene(name: str | None, cfg: dict) -> tuple[str, int]:
    if name is None:
        return "train", 0
    parts = name.split("-")
    if len(parts) != 3 or parts[0] != "synth" or parts[1] not in ("train", "test") or not parts[2].isdigit():
        raise AllogridError(f"--scene {name!r}: expected a synthetic scene name like synth-train-0000")
    split, index = parts[1], int(parts[2])
    if index >= cfg[f"scenes_{split}"]:
        raise AllogridError(f"--scene {name!r}: synth.scenes_{split} is {cfg[f'scenes_{split}']}")
    return split, index


def draw_preview(cfg: dict, out: Path, scene: str | None = None, at_s: float | None = None) -> Path:
    """Simulate ``scene`` again (it is deterministic) and draw it to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from allogrid.data.synth.lidar import LidarModel
    from allogrid.data.synth.scene import (
        LIDAR_XYZ_EGO_M,
        LIDAR_YAW_IN_EGO_RAD,
        check_params,
        scene_rng,
        simulate_scene,
        sweep_points,
    )
    from allogrid.data.synth.world import CURB_M, LOT_OFFSET_M, box_corners

    check_params(cfg)
    split, index = _parse_scene(scene, cfg)
    sim = simulate_scene(cfg, split, index)
    k = sim.n_sweeps // 2 if at_s is None else int(np.clip(round(at_s * 20.0), 0, sim.n_sweeps - 1))
    points, _ = sweep_points(sim, k, LidarModel.from_params(cfg), sim.world.segments(), scene_rng(cfg["seed"], split, index, 1))
    xy, yaw = sim.xy_m[k, 0], sim.yaw_rad[k, 0]
    # sensor frame -> global: the sensor's x axis points at yaw + LIDAR_YAW_IN_EGO_RAD
    c, s = np.cos(yaw), np.sin(yaw)
    origin = xy + np.array([c * LIDAR_XYZ_EGO_M[0], s * LIDAR_XYZ_EGO_M[0]])
    a = yaw + LIDAR_YAW_IN_EGO_RAD
    gx = origin[0] + np.cos(a) * points[:, 0] - np.sin(a) * points[:, 1]
    gy = origin[1] + np.sin(a) * points[:, 0] + np.cos(a) * points[:, 1]

    world = sim.world
    pop = sim.population
    size = world.size_m
    fig, axes = plt.subplots(1, 2, figsize=(18, 9), dpi=110)
    name = scene or f"synth-{split}-{index:04d}"
    boxes = box_corners(sim.xy_m[k], sim.yaw_rad[k], pop.agents.length, pop.agents.width)
    path = pop.agents.paths[0, : pop.agents.n_points[0]]
    for panel, ax in enumerate(axes):
        for x in world.road_x_m:
            ax.add_patch(plt.Rectangle((x - LOT_OFFSET_M, 0), 2 * LOT_OFFSET_M, size, color="#e8e8e8", zorder=0))
            ax.add_patch(plt.Rectangle((x - CURB_M, 0), 2 * CURB_M, size, color="#c8c8c8", zorder=0))
        for y in world.road_y_m:
            ax.add_patch(plt.Rectangle((0, y - LOT_OFFSET_M), size, 2 * LOT_OFFSET_M, color="#e8e8e8", zorder=0))
            ax.add_patch(plt.Rectangle((0, y - CURB_M), size, 2 * CURB_M, color="#c8c8c8", zorder=0))
        ax.add_collection(PolyCollection(world.polygons, facecolors=[KIND_COLOURS[kd] for kd in world.kinds],
                                         edgecolors="none", zorder=1))
        ax.plot(path[:, 0], path[:, 1], color=AGENT_COLOURS["ego"], lw=0.8, ls=":", zorder=3)
        ax.plot(sim.xy_m[:, 0, 0], sim.xy_m[:, 0, 1], color=AGENT_COLOURS["ego"], lw=2.0, zorder=3,
                label="ego path in the scene (dotted: its route)")
        ax.add_collection(PolyCollection(list(boxes), facecolors=[AGENT_COLOURS[kd] for kd in pop.kind],
                                         edgecolors="k", linewidths=0.3, zorder=4))
        sc = ax.scatter(gx, gy, c=points[:, 2] + LIDAR_XYZ_EGO_M[2], s=0.2 if panel == 0 else 0.6,
                        cmap="viridis", vmin=0, vmax=6, zorder=5)
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        if panel == 0:
            ax.set_xlim(0, size)
            ax.set_ylim(0, size)
            ax.set_title(f"{name}: the world, {len(pop.kind) - 1} agents")
        else:
            half = 45.0
            ax.set_xlim(xy[0] - half, xy[0] + half)
            ax.set_ylim(xy[1] - half, xy[1] + half)
            ax.set_title(f"around the ego at t = {sim.times_s[k]:.1f} s: one sweep, {len(points)} points")
            for kind, colour in AGENT_COLOURS.items():
                ax.plot([], [], "s", color=colour, label=kind)
            ax.plot([], [], "s", color=KIND_COLOURS[3], label="parked vehicle")
            ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(sc, ax=axes, fraction=0.02, label="lidar return height [m]")
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    log.info("preview of %s written to %s", name, out)
    return out
