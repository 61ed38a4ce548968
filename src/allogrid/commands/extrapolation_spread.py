"""How much of the filter extrapolation's error a spread that grows with the horizon removes (the choice of base_spread_px).

Scores the extrapolation with its moved dynamic mass blurred by sigma = s x k px at step k and
scaled by decay ** k, on a finished run's training and test windows (horizon and sizes from the
sequences folder's meta.json), and prints each against persistence (allogrid.analysis.extrapolation_spread).
"""

from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--sequences", type=Path, default=Path("resources/sequences"), help="the sequences stage's folder")
    parser.add_argument("--frame", default="allo", choices=["allo", "ego"], help="the frame kind to analyse")
    parser.add_argument("--size", type=int, help="input size to score at (default: the folder's largest)")
    parser.add_argument("--spreads", type=float, nargs="+", default=[0.0, 0.04, 0.06, 0.08],
                        help="sigma per predicted step, pixels (default: %(default)s)")
    parser.add_argument("--decays", type=float, nargs="+", default=[1.0, 0.99], help="(default: %(default)s)")


def run(args) -> int:
    from allogrid.analysis.extrapolation_spread import report, sweep
    from allogrid.analysis.run_files import SequencesFolder

    folder = SequencesFolder.open(args.sequences, args.frame)
    size = folder.size(args.size)
    print("\n".join(report(folder, size, sweep(folder, size, args.spreads, args.decays))))
    return 0
