"""The sentences under Table I, written from the run's scores (``results/findings.md``).

What beats what is a statement about intervals, so it is computed, not typed: for each frame,
which networks have an MSE below each baseline's with the paired 95 % interval of the ratio
excluding 1 (``relative.relative_mse``); each model against its own base; and, for each
network whose allo and ego models are one configuration, how its allo - ego gap compares
with its base's on the same windows (a paired contrast of the four scorings); and each model's
allo - ego gap beside that of the oracle of the ego's own motion (``ego_persistence``: the last
frame moved to the future ego poses; on the allo grid persistence), so that what of a gap is
the ego's motion alone is read off.
"""

from __future__ import annotations

from allogrid.metrics.bootstrap import paired_contrast
from allogrid.report.paired import config_difference
from allogrid.report.paper import FRAME_NAMES, display_name
from allogrid.report.relative import BASE_OF_HEAD, Relative, relative_mse
from allogrid.report.results import Entry

TITLE = "**Findings** (written by `allogrid report` from this run's scores)"


def _ratio(rel: Relative) -> str:
    return f"{rel.value:.3f} [{rel.lo:.3f}, {rel.hi:.3f}]"


def _names(items: list[tuple[Entry, Relative]]) -> str:
    return ", ".join(f"{display_name(e.net)} {_ratio(r)}" for e, r in items) or "none"


def _frame_name(frame: str) -> str:
    name = FRAME_NAMES.get(frame, frame)
    return name[0].lower() + name[1:]


def against_baselines(entries: list[Entry], frame: str) -> str | None:
    """One sentence per frame: the networks below each baseline (interval excluding 1), then the rest."""
    networks = [e for e in entries if e.frame == frame and not e.baseline and e.result]
    baselines = [e for e in entries if e.frame == frame and e.baseline and e.result]
    if not networks or not baselines:
        return None
    parts = []
    for base in baselines:
        rels = [(e, relative_mse(e, base)) for e in networks]
        rels = [(e, r) for e, r in rels if r is not None]
        if not rels:
            continue
        below = [(e, r) for e, r in rels if r.below]
        rest = [(e, r) for e, r in rels if not r.below]
        text = f"below {display_name(base.net)}: {_names(below)}"
        if rest:
            text += f" (not: {_names(rest)})"
        parts.append(text)
    if not parts:
        return None
    return (f"On the {_frame_name(frame)}, the networks whose MSE relative to a baseline's has its 95% paired "
            "interval below 1 — " + "; ".join(parts) + ".")


def against_own_base(entries: list[Entry], vs_base: dict[str, Relative | None]) -> str | None:
    """Which of the trained models moved below their own base, and which learnt nothing measurable."""
    rows = [(e, vs_base.get(e.key)) for e in entries if not e.baseline and e.result]
    rows = [(e, r) for e, r in rows if r is not None]
    if not rows:
        return None

    def label(e: Entry, r: Relative) -> str:
        return f"{display_name(e.net)} on the {e.frame} grid {_ratio(r)}"

    below = [label(e, r) for e, r in rows if r.below]
    above = [label(e, r) for e, r in rows if r.above]
    level = [label(e, r) for e, r in rows if not r.below and not r.above]
    text = (f"Against its own base (persistence for a residual head on the frame fed or original outputs, the "
            f"spread extrapolation for a hybrid), {len(below)} of {len(rows)} trained models are below 1 with the "
            f"interval excluding it: {', '.join(below) or 'none'}.")
    if level:
        text += f" Indistinguishable from their base (nothing learnt that the test windows show): {', '.join(level)}."
    if above:
        text += f" Worse than their base: {', '.join(above)}."
    return text


def _gap_of(allo: Entry, ego: Entry, allo_base: Entry, ego_base: Entry, share: bool = False) -> str | None:
    """``allo``'s allo - ego MSE gap beside ``allo_base``'s and their difference, each with its
    paired interval; ``share``: the difference's share of ``allo``'s gap too."""
    terms = [allo.terms("mse"), ego.terms("mse"), allo_base.terms("mse"), ego_base.terms("mse")]
    if any(t is None for t in terms) or len({t[0].shape for t in terms}) != 1:
        return None
    samples, seed = int(allo.result.get("bootstrap_samples", 1000)), int(allo.result.get("seed", 0))
    gap = paired_contrast(terms[:2], [100.0, -100.0], samples, seed)
    base_gap = paired_contrast(terms[2:], [100.0, -100.0], samples, seed)
    extra = paired_contrast(terms, [100.0, -100.0, -100.0, 100.0], samples, seed)
    side = "excludes 0" if extra[1] > 0 or extra[2] < 0 else "includes 0"
    of_gap = f", {100 * extra[0] / gap[0]:.0f} % of its gap" if share and gap[0] != 0 else ""
    return (f"{display_name(allo.net)} {gap[0]:+.3f} [{gap[1]:+.3f}, {gap[2]:+.3f}] against "
            f"{display_name(allo_base.net)}'s {base_gap[0]:+.3f} [{base_gap[1]:+.3f}, {base_gap[2]:+.3f}], a "
            f"difference of {extra[0]:+.3f} [{extra[1]:+.3f}, {extra[2]:+.3f}] (its interval {side}{of_gap})")


def gaps(entries: list[Entry]) -> str | None:
    """Each comparable network's allo - ego MSE gap beside its base's, on the same windows."""
    by_key = {(e.net, e.frame): e for e in entries if e.result is not None}
    parts = []
    for (net, frame), allo in by_key.items():
        ego = by_key.get((net, "ego"))
        if frame != "allo" or allo.baseline or ego is None or config_difference(allo, ego) is not None:
            continue
        base_net = BASE_OF_HEAD[allo.head]
        allo_base, ego_base = by_key.get((base_net, "allo")), by_key.get((base_net, "ego"))
        if allo_base is None or ego_base is None:
            continue
        text = _gap_of(allo, ego, allo_base, ego_base)
        if text:
            parts.append(text)
    if not parts:
        return None
    return ("Allo − ego MSE ×10⁻² of each network beside that of its base, paired over the same windows: "
            + "; ".join(parts) + ". A negative difference is a gain of the allo-centric grid that the network "
            "adds to the one its base already has.")


ORACLE = "ego_persistence"


def oracle_gaps(entries: list[Entry]) -> str | None:
    """Persistence's and each comparable network's allo - ego MSE gap beside the oracle's
    (``ORACLE``), paired over the same windows, and the share of each gap beyond the oracle's.
    The oracle holds the world still and moves it with the ego alone, so its gap is what is left
    of persistence's once the ego's own motion is known: persistence's gap beyond it is the
    ego's motion exactly. For a network the same split reads its gap beyond the oracle's as
    the part the ego's motion accounts for, supposing that what the allo grid gains apart from
    the ego's motion is for it what it is for persistence."""
    by_key = {(e.net, e.frame): e for e in entries if e.result is not None}
    oracle_allo, oracle_ego = by_key.get((ORACLE, "allo")), by_key.get((ORACLE, "ego"))
    if oracle_allo is None or oracle_ego is None:
        return None
    parts = []
    for (net, frame), allo in by_key.items():
        ego = by_key.get((net, "ego"))
        # persistence (what the oracle adds the ego's motion to) and the networks read as one system
        compared = net == "persistence" or (not allo.baseline and config_difference(allo, ego or allo) is None)
        if frame != "allo" or ego is None or not compared:
            continue
        text = _gap_of(allo, ego, oracle_allo, oracle_ego, share=True)
        if text:
            parts.append(text)
    if not parts:
        return None
    return (f"Allo − ego MSE ×10⁻² beside that of the oracle of the ego's own motion ({display_name(ORACLE)}: the "
            "last input frame moved to the future ego poses, which no predictor has; on the allo grid it is "
            "persistence), paired over the same windows: " + "; ".join(parts) + ". The oracle's gap is what is "
            "left of the allo grid's advantage once the ego's motion is known, so a model's gap beyond it (the "
            "difference, and its share of the model's gap) is the part the ego's own motion accounts for: for "
            "persistence exactly, for a network if what the allo grid gains apart from the ego's motion is the same "
            "for it as for persistence. An interval excluding 0: on the ego grid the model does not make up for "
            "the ego's motion.")


def markdown(entries: list[Entry], vs_base: dict[str, Relative | None], paired_windows: bool) -> str:
    """The findings paragraph; ``paired_windows``: both frames' test sets hold the same windows."""
    frames = list(dict.fromkeys(e.frame for e in entries))
    sentences = [against_baselines(entries, f) for f in frames]
    sentences.append(against_own_base(entries, vs_base))
    if paired_windows:
        sentences.append(gaps(entries))
        sentences.append(oracle_gaps(entries))
    body = [s for s in sentences if s]
    if not body:
        return ""
    return TITLE + "\n\n" + "\n\n".join(body) + "\n"
