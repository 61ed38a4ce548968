"""Fig. 4 style qualitative panels and GIF animations of the chosen test sequences.

Panel: one row for the target (its first column is the last input frame, X_t) and one
row per model, columns at the horizons of ``report.figure_horizons_s`` (paper: 0.5, 1.5,
2.5 s). Frames are shown as stored: RGB = P(unknown), P(dynamic), P(static), masked to
the common region, row 0 ahead, so the ego heads up.
Animation: the truth and every model and baseline of the frame kind side by side; the ten
input frames first (the same in every tile), then the 25 predicted ones, each predicted frame
with the common region it is scored on outlined.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from allogrid.report.paper import FRAME_NAMES, display_name

log = logging.getLogger(__name__)


def hwc(frame_chw: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.moveaxis(frame_chw, 0, -1))


def horizon_index(horizon_s: float, dt_s: float, frames_out: int) -> int | None:
    k = int(round(horizon_s / dt_s)) - 1
    return k if 0 <= k < frames_out else None


def panel(frame: str, position: int, target: dict, models: dict[str, dict], horizons_s, path: Path, dpi: int,
          where: str = "") -> None:
    """One Fig. 4 panel; ``target`` and each of ``models`` are evaluate npz dicts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt_s = float(target["dt_s"])
    frames_out = target["targets"].shape[1]
    cols = [("last input (t)", None)] + [(f"t + {h:g} s", horizon_index(h, dt_s, frames_out)) for h in horizons_s]
    rows = [("Target", target)] + [(display_name(net), z) for net, z in models.items()]
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(1.7 * len(cols), 1.75 * len(rows) + 0.4), squeeze=False)
    for r, (name, z) in enumerate(rows):
        for c, (title, k) in enumerate(cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
            if r == 0:
                ax.set_title(title, fontsize=8)
            if k is None and c == 0:
                img = z["inputs"][position, -1] if r == 0 else None
            elif k is None:
                img = None
            else:
                img = z["targets"][position, k] if r == 0 else z["predictions"][position, k]
            if img is None:
                ax.set_axis_off()
                if c == 0:
                    ax.text(0.5, 0.5, name, ha="center", va="center", fontsize=8, transform=ax.transAxes)
                continue
            ax.imshow(hwc(img), interpolation="nearest")
    seq = int(target["indices"][position])
    turn = float(target["heading_change_rad"][position])
    turn_txt = "" if np.isnan(turn) else f", ego heading change {np.degrees(turn):.0f}°"
    fig.suptitle(f"{FRAME_NAMES.get(frame, frame)}: test sequence {seq}{where}{turn_txt}", fontsize=9)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.02, top=0.9, wspace=0.05, hspace=0.08)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


# the outline of the common region: yellow is no state's colour (R, G, B = unknown,
# dynamic, static; free is black), so it stands out over every cell it crosses
OUTLINE_RGB = (255, 255, 0)


def _tile(img_chw: np.ndarray, side: int, region: np.ndarray | None = None):
    """A frame scaled to ``side`` px; given ``region`` (H, W) bool, its edge drawn over it."""
    from PIL import Image

    tile = Image.fromarray(hwc(img_chw)).resize((side, side), Image.NEAREST)
    if region is None:
        return tile
    scaled = np.asarray(Image.fromarray(np.asarray(region, np.uint8) * 255).resize((side, side), Image.NEAREST)) > 0
    # a cell inside whose 4-neighbour is outside (or off the image) is on the edge
    padded = np.pad(scaled, 1, constant_values=False)
    interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    pixels = np.array(tile)
    pixels[scaled & ~interior] = OUTLINE_RGB
    return Image.fromarray(pixels)


def _label(draw, text: str, width: int) -> str:
    """``text`` cut to fit ``width`` pixels of ``draw``'s font, with an ellipsis where cut."""
    if draw.textlength(text) <= width:
        return text
    while text and draw.textlength(text + "…") > width:
        text = text[:-1]
    return text + "…"


def animation(position: int, target: dict, models: dict[str, dict], path: Path, fps: float, min_side: int = 128,
              region: np.ndarray | None = None) -> None:
    """A GIF of the truth and predictions side by side; tiles are scaled to a common size, each
    labelled with its name (cut to the tile) above the time.

    ``region``: the window's common region, (frames, H, W) bool, outlined on every tile of
    the last ``frames`` frames: all of them (inputs + outputs, as `allogrid predict` has) or the
    predicted ones only (the report's: the evaluation keeps the scored frames' region)."""
    from PIL import Image, ImageDraw

    sources = [("truth", target["targets"])] + [(display_name(n), z["predictions"]) for n, z in models.items()]
    side = max(min_side, max(s[1].shape[-1] for s in sources))
    inputs = target["inputs"][position]
    label_h = 26
    frames = []
    n_in, n_out = inputs.shape[0], target["targets"].shape[1]
    first_outlined = n_in + n_out - (0 if region is None else len(region))
    dt_s = float(target["dt_s"])
    for t in range(n_in + n_out):
        canvas = Image.new("RGB", (side * len(sources) + 2 * (len(sources) - 1), side + label_h), (255, 255, 255))
        draw = ImageDraw.Draw(canvas)
        outline = region[t - first_outlined] if region is not None and t >= first_outlined else None
        for i, (name, arr) in enumerate(sources):
            img = inputs[t] if t < n_in else arr[position, t - n_in]
            x = i * (side + 2)
            canvas.paste(_tile(img, side, outline), (x, label_h))
            draw.text((x + 2, 1), _label(draw, "input" if t < n_in else name, side - 4), fill=(0, 0, 0))
            draw.text((x + 2, 13), f"{(t - n_in + 1) * dt_s:+.1f} s", fill=(0, 0, 0))
        frames.append(canvas.convert("P", palette=Image.ADAPTIVE))
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)


def qualitative(frame: str, by_model: dict[str, dict], horizons_s, out_dir: Path, fps: float, dpi: int,
                windows: list[dict] | None = None) -> list[Path]:
    """Panels and GIFs for every stored sequence of one frame kind; returns the files written.

    ``windows``: the sequences stage's ``meta.json["test"]["windows"]``, to name each
    sequence's scene in the panel title.

    The target rows come from the first model's npz; models whose stored sequences differ
    from it (another test set) are left out with a warning.
    """
    if not by_model:
        return []
    first = next(iter(by_model.values()))
    same = {}
    for net, z in by_model.items():
        if np.array_equal(z["indices"], first["indices"]):
            same[net] = z
        else:
            log.warning("%s/%s stored sequences %s, not %s: left out of the figures", net, frame,
                        z["indices"].tolist(), first["indices"].tolist())
    written = []
    for position in range(len(first["indices"])):
        p = out_dir / f"fig4_{frame}_{position}.png"
        seq = int(first["indices"][position])
        where = ""
        if windows is not None and seq < len(windows):
            where = f" ({windows[seq].get('scene', '?')}, from frame {windows[seq].get('start_frame', '?')})"
        panel(frame, position, first, same, horizons_s, p, dpi, where)
        g = out_dir / f"anim_{frame}_{position}.gif"
        # the region each predicted frame is scored on (the evaluation keeps it with the targets)
        animation(position, first, same, g, fps, region=first["masks"][position])
        h = g.with_suffix(".html")
        animation_page(g, h, f"{frame} test sequence {seq}{where}: the truth beside every model and baseline, "
                             "the common region outlined")
        written += [p, g, h]
    return written


def animation_page(gif: Path, out: Path, caption: str) -> None:
    """``gif`` inside an HTML page of its own: Snakemake's HTML report shows an HTML result in
    place but a GIF only as a download, so the report lists the pages (the GIF is kept beside
    for the README and for viewers)."""
    import base64
    import html

    data = base64.b64encode(gif.read_bytes()).decode("ascii")
    out.write_text("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + html.escape(gif.stem)
                   + "</title></head>\n<body style=\"margin:0\"><p style=\"font-family:sans-serif\">"
                   + html.escape(caption) + "</p>\n<img alt=\"" + html.escape(gif.stem)
                   + "\" src=\"data:image/gif;base64," + data + "\">\n</body></html>\n")
