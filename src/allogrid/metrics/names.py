"""The names of the scores `allogrid evaluate` writes, in Table I's order and then the
beyond-paper ones: a module of its own so that the report and its DVC files can name them
without importing torch (2-3 s of every report job)."""

PAPER_METRICS = ("mse", "ssim", "lpips")
BEYOND_METRICS = ("dyn_survival", "static_recall", "static_iou")
METRICS = PAPER_METRICS + BEYOND_METRICS
