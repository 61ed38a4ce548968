"""The names of the scores `allogrid evaluate` writes, in Table I's order and then the
beyond-paper ones: a module of its own so that the report and its DVC files can name them
without importing torch (2-3 s of every report job)."""

PAPER_METRICS = ("mse", "ssim", "lpips")
BEYOND_METRICS = ("dyn_survival", "static_recall", "static_iou")
# the moving part of the scene alone (allogrid.metrics.moving), appended so that the columns
# and keys before them keep their places
MOVING_METRICS = ("dyn_mse", "dyn_recall", "dyn_precision")
# the velocity end-point error of the models that predict a velocity field, and over what share
# of the truth's moving cells (allogrid.metrics.velocity_error); null for the others
VELOCITY_METRICS = ("epe", "epe_coverage")
METRICS = PAPER_METRICS + BEYOND_METRICS + MOVING_METRICS + VELOCITY_METRICS
