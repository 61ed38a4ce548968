"""The names of the scores `allogrid evaluate` writes, in Table I's order and then the
beyond-paper ones: a module of its own so that the report and its DVC files can name them
without importing torch (2-3 s of every report job)."""

PAPER_METRICS = ("mse", "ssim", "lpips")
BEYOND_METRICS = ("dyn_survival", "static_recall", "static_iou")
# the moving part of the scene alone (allogrid.metrics.moving), appended so that the columns
# and keys before them keep their places
MOVING_METRICS = ("dyn_mse", "dyn_recall", "dyn_precision")
METRICS = PAPER_METRICS + BEYOND_METRICS + MOVING_METRICS
