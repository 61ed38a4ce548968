"""The velocity end-point error of the models that predict a velocity field beside their grids.

The 4-D occupancy forecasting literature reports a flow error beside the occupancy scores.
Here the models that predict a velocity are the filter's extrapolations (``extrapolation``,
``extrapolation_spread``): each moved cell's dynamic mass carries the velocity it moved with
(``models.baselines.extrapolated_velocity``). The reference is what the study takes as the
truth everywhere: the grid filter's own future frames, so its velocity estimate at each
future frame (the sequences stage's ``test_future_velocity_<size>.npy``, m/s).

Per future frame, inside the common region, the *scored* cells are those dynamic in the
target (P(dynamic) at least ``moving.DYNAMIC_THRESHOLD``) where the reference has an
estimate (a velocity other than (0, 0), the grid files' "no estimate"):

- **EPE** (``epe``): over the scored cells where the prediction has a velocity (moved
  dynamic mass with an estimate of at least ``baselines.MIN_MOVED_MASS``), the mean
  Euclidean norm of predicted minus reference velocity, in m/s.
- **EPE coverage** (``epe_coverage``): the share of the scored cells where the prediction
  has a velocity, i.e. over how much of the truth's moving cells the EPE was taken.

A scored cell where the prediction has no velocity is counted in the coverage, not as a
velocity of 0: as 0, an agent the prediction lost (which ``dyn_recall`` already charges)
would add its whole speed to the EPE, which would then rank the models by how fast the
agents they lose drive rather than by how right the velocities they carry are.

Each is a per-frame (numerator, denominator) pair, as in ``moving.py``, so a horizon's value
over the test set is a ratio of sums with the same bootstrap intervals. A frame with no
scored cell gives (0, 0) for both, one with no covered scored cell (0, 0) for the EPE: it
adds nothing to the ratio. A model without a velocity prediction (the networks and the other
baselines) has (0, 0) everywhere: null in the metrics JSON and "n/a" in the tables, never 0.
"""

from __future__ import annotations

import torch

from allogrid.metrics.moving import DYNAMIC_THRESHOLD, dynamic_cells


def velocity_error_terms(pred_velocity: torch.Tensor, covered: torch.Tensor, ref_velocity: torch.Tensor,
                         target: torch.Tensor, mask: torch.Tensor,
                         threshold: float = DYNAMIC_THRESHOLD) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """(numerator, denominator) per frame of ``epe`` and ``epe_coverage``.

    pred_velocity, ref_velocity: (..., 2, H, W) in one unit (m/s); covered: (..., H, W) bool,
    where the prediction has a velocity; target: (..., 3, H, W) in [0, 1]; mask: (..., H, W)
    bool, the common region.
    """
    scored = dynamic_cells(target, mask, threshold) & (ref_velocity != 0).any(dim=-3)
    hit = scored & covered
    error = torch.where(hit, torch.linalg.vector_norm(pred_velocity - ref_velocity, dim=-3), 0.0)

    def count(cells: torch.Tensor) -> torch.Tensor:
        return cells.sum(dim=(-2, -1)).to(error.dtype)

    return {
        "epe": (error.sum(dim=(-2, -1)), count(hit)),
        "epe_coverage": (count(hit), count(scored)),
    }
