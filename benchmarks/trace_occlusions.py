"""The occlusion events of one scene of a dataroot, event by event, as `allogrid grids` scores them.

    python benchmarks/trace_occlusions.py --params params.yaml --scene synth-test-0005
    python benchmarks/trace_occlusions.py --params params.yaml --scene synth-test-0001 \\
        --follow 0ef7da --from-s 7.5 --to-s 11.8

Runs the filter over the scene (no views are rendered, so it takes about half the time
of `allogrid grids`) with the scorer of ``allogrid.grids.accuracy`` beside it, and prints
each occlusion event: the agent (token prefix, size, speed and range when the event
ended), its dynamic mass at the last hit, whether the filter held it as dynamic then (the
events that count), and the first ratios of its box mass to that mass, one per frame.
``--follow`` prints, for the agents whose token starts with the prefix, frame by frame
between the two times (seconds from the scene's start): range, speed, hit and cleared
cells, the dynamic mass in the box, and the particles in the box and around it (up to 6 m
ahead and behind): their total weight, mass-weighted velocity along the agent's heading
(mean and spread), the share of that mass on particles confirmed ``velocity_min_age``
steps in a row, and their mean position along the heading relative to the box centre.
A probe: it prints what it measured and asserts nothing.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch

from allogrid.data import synth_truth
from allogrid.data.reader import SceneReader
from allogrid.grids.accuracy import AccuracyScorer, summary
from allogrid.grids.config import grids_config, window_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.params import load

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


def particle_summary(filt, mask: np.ndarray, along_m: np.ndarray, v_along: np.ndarray, min_age: int) -> str:
    p = filt.particles
    w = p.weight.numpy()[mask]
    total = w.sum()
    if total <= 0:
        return "no mass"
    v = v_along[mask]
    mean = (w * v).sum() / total
    spread = math.sqrt(max((w * (v - mean) ** 2).sum() / total, 0.0))
    confirmed = w[p.age.numpy()[mask] >= min_age].sum() / total
    position = (w * along_m[mask]).sum() / total
    return f"w {total:5.2f} v {mean:5.1f}+-{spread:4.1f} confirmed {confirmed:.2f} at {position:+5.1f} m"


def follow_line(t_s, filt, scorer, boxes, k, frame, info, min_age) -> str:
    rows, cols, inside = scorer._box_cells(boxes, k, filt.geom, filt.reference_xy_m)
    if inside is None:
        return f"t {t_s:5.1f} outside the grid"
    hit = (info.hits.numpy()[rows, cols] > 0) & inside
    cleared = (info.m_free.numpy()[rows, cols] > 0) & inside
    box_mass = float((filt.dynamic.numpy()[rows, cols] * inside).sum())
    centre = boxes.center_xy_m[k] - filt.reference_xy_m
    v_true = np.nan_to_num(boxes.velocity_xy_mps[k])
    speed = float(np.linalg.norm(v_true))
    heading = v_true / max(speed, 1e-6)
    offset = filt.particles.xy_m.numpy() - centre
    along = offset @ heading
    across = offset @ np.array([-heading[1], heading[0]])
    v_along = filt.particles.v_mps.numpy() @ heading
    half_l, half_w = boxes.size_lw_m[k] / 2
    in_box = (np.abs(along) < half_l + 0.5) & (np.abs(across) < half_w + 0.5)
    near = (np.abs(along) < half_l + 6.0) & (np.abs(across) < half_w + 1.5)
    distance = float(np.linalg.norm(boxes.center_xy_m[k] - np.asarray(frame.ego_xy_m)))
    return (f"t {t_s:5.1f} range {distance:4.1f} speed {speed:4.1f} hit {int(hit.sum()):2d} "
            f"cleared {int(cleared.sum()):2d} cells {int(inside.sum()):3d} box mass {box_mass:5.2f} | "
            f"box: {particle_summary(filt, in_box, along, v_along, min_age)} | "
            f"around: {particle_summary(filt, near, along, v_along, min_age)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=PARAMS)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--follow", default=None, help="token prefix of agents to print frame by frame")
    ap.add_argument("--from-s", type=float, default=0.0)
    ap.add_argument("--to-s", type=float, default=math.inf)
    ap.add_argument("--ratios", type=int, default=15, help="ratios printed per event")
    args = ap.parse_args()
    params = load(args.params)
    cfg, wcfg = grids_config(params), window_config(params)
    torch.set_num_threads(1)
    ds = params["dataset"]
    reader = SceneReader(ds["root"], ds["version"], ds.get("test_version"))
    static_map = synth_truth.load_static_map(ds["root"], args.scene)
    scorer = AccuracyScorer(cfg.accuracy, static_map.lookup, cfg.sensor.max_range_m)
    agents: dict[str, str] = {}  # token -> "size, speed, range" at its latest frame
    end_event = scorer._end_occlusion

    def print_then_end(token: str, t_s: float) -> None:
        ev = scorer.occluded.get(token)
        if ev is not None and ev.ratios:
            ratios = " ".join(f"{r:.2f}" for _, r in ev.ratios[:args.ratios])
            print(f"event {token[:6]} lost at {ev.start_s - t_first:5.1f} s  {agents.get(token, '')}  "
                  f"mass at last hit {ev.mass_at_last_hit:5.2f}  detected {str(ev.detected):5}  ratios {ratios}")
        end_event(token, t_s)

    scorer._end_occlusion = print_then_end
    filt, t_first = None, None
    for frame in reader.frames(args.scene, rate_hz=1.0 / wcfg.dt_s):
        if filt is None:
            filt = DynamicGridFilter(cfg, frame.ego_xy_m, device="cpu")
        info = filt.step(frame.points_ego, frame.sensor_xyz_ego_m, frame.ego_xy_m, frame.ego_yaw_rad, wcfg.dt_s)
        boxes = reader.boxes(args.scene, frame.timestamp_us)
        t_s = frame.timestamp_us * 1e-6
        t_first = t_s if t_first is None else t_first
        for k, token in enumerate(boxes.instance_token):
            speed = float(np.linalg.norm(np.nan_to_num(boxes.velocity_xy_mps[k])))
            distance = float(np.linalg.norm(boxes.center_xy_m[k] - np.asarray(frame.ego_xy_m)))
            length, width = boxes.size_lw_m[k]
            agents[token] = f"{length:.1f} x {width:.1f} m, {speed:4.1f} m/s, {distance:4.0f} m away"
        scorer.update(t_s, filt, info.hits, boxes, frame.ego_xy_m, info.m_free)
        if args.follow and args.from_s <= t_s - t_first <= args.to_s:
            for k, token in enumerate(boxes.instance_token):
                if token.startswith(args.follow):
                    print(token[:6], follow_line(t_s - t_first, filt, scorer, boxes, k, frame, info,
                                                 cfg.filter.velocity_min_age))
    s = summary([scorer.result()])
    print(f"{args.scene}: {s['occlusion_events_all']} events, {s['occlusion_events_undetected']} of agents not "
          f"held as dynamic; KM median {s['occlusion_persistence_km_median_s']} s over the detected ones, "
          f"{s['occlusion_persistence_km_median_all_s']} s over all")


if __name__ == "__main__":
    main()
