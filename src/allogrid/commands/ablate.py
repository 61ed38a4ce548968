"""Ablation: each variant of the parameters trained on a finished run's sequences and scored on its test windows.

A variant is NAME=JSON, a mapping of dotted params keys to override (models.*.key sets the key
in every network's block). Each (variant, net, frame) trains in its own process on one thread
into --work, then is scored beside the baselines (allogrid.analysis.ablation). Prints a table
and writes every figure to --out (default: <work>/ablation.json).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--sequences", type=Path, default=Path("resources/sequences"), help="the sequences stage's folder")
    parser.add_argument("--work", type=Path, default=Path("/tmp/allogrid-ablation"), help="where the variants train")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=JSON", help="dotted overrides")
    parser.add_argument("--nets", nargs="+", help="networks (default: train.nets)")
    parser.add_argument("--frames", nargs="+", help="frame kinds (default: train.frames)")
    parser.add_argument("--jobs", type=int, default=2, help="trainings at a time (default: %(default)s)")
    parser.add_argument("--report-only", action="store_true", help="train nothing: tabulate what --work holds")
    parser.add_argument("--out", type=Path, help="JSON of every figure")
    parser.add_argument("--child", nargs=4, metavar=("TAG", "NET", "FRAME", "CHANGES"), help=argparse.SUPPRESS)


def parse_variants(items: list[str]) -> dict[str, dict]:
    from allogrid.errors import AllogridError

    variants = {}
    for item in items or ["default={}"]:
        name, sep, text = item.partition("=")
        try:
            variants[name] = json.loads(text) if sep else None
        except json.JSONDecodeError as exc:
            raise AllogridError(f"--variant {item!r}: expected NAME=JSON ({exc})") from None
        if not isinstance(variants[name], dict):
            raise AllogridError(f"--variant {item!r}: expected NAME=JSON of an object of dotted keys")
    return variants


def run(args) -> int:
    import time

    from allogrid.analysis import ablation
    from allogrid.atomic import write_text_atomic
    from allogrid.params import load, params_argv

    params = load(args.params)
    if args.child:
        tag, net, frame, changes = args.child
        ablation.train_and_score(ablation.override(params, json.loads(changes)), args.sequences, args.work, tag, net, frame)
        return 0
    variants = parse_variants(args.variant)
    for changes in variants.values():
        ablation.override(params, changes)  # a key the params lack fails before any training
    jobs = [(tag, net, frame) for tag in variants for net in (args.nets or params["train"]["nets"])
            for frame in (args.frames or params["train"]["frames"])]
    t0 = time.perf_counter()
    if args.report_only:
        results = [(j, 0 if (args.work / j[0] / f"{j[1]}_{j[2]}.terms.npz").is_file() else 1) for j in jobs]
    else:
        args.work.mkdir(parents=True, exist_ok=True)
        results = ablation.launch_all(jobs, params_argv(args.params), args.sequences, args.work, variants, args.jobs)
    wall = time.perf_counter() - t0
    cache: dict = {}
    rows = [ablation.row(params, variants, job, args.sequences, args.work, cache) for job, rc in results if rc == 0]
    out = args.out or args.work / ("ablation_partial.json" if args.report_only else "ablation.json")
    write_text_atomic(out, json.dumps({"variants": variants, "rows": rows, "wall_s": wall}, indent=1) + "\n")
    print(f"{len(jobs)} trainings in {wall:.0f} s ({args.jobs} at a time, 1 thread each); figures in {out}")
    print("\n".join(ablation.table(rows)))
    return 0 if all(rc == 0 for _, rc in results) else 1
