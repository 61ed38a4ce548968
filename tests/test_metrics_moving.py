"""The scores of the moving part (allogrid.metrics.moving) on hand-made grids."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from allogrid.metrics.evaluate import evaluate_sequences, per_frame_table, summarise
from allogrid.metrics.moving import moving_terms, within_one_cell

H = W = 12


def grid(dynamic_cells=(), value=1.0) -> torch.Tensor:
    """(3, H, W): free everywhere, P(dynamic) = ``value`` at the (row, col) cells given."""
    g = torch.zeros(3, H, W)
    for r, c in dynamic_cells:
        g[1, r, c] = value
    return g


def block(r0, c0, rows=2, cols=3):
    return [(r, c) for r in range(r0, r0 + rows) for c in range(c0, c0 + cols)]


def scores(pred, target, mask=None):
    mask = torch.ones(H, W, dtype=torch.bool) if mask is None else mask
    return {k: (float(a), float(b)) for k, (a, b) in moving_terms(pred, target, mask).items()}


def test_a_blob_moved_by_two_cells_counts_only_its_overlap_within_one_cell():
    # truth: a 2 x 3 blob at columns 4-6; prediction: the same blob at columns 6-8, two cells on
    truth, pred = grid(block(5, 4)), grid(block(5, 6))
    s = scores(pred, truth)
    # dilated by one cell, the prediction covers columns 5-9: truth columns 5, 6 are recalled (4 of 6)
    assert s["dyn_recall"] == (4.0, 6.0)
    # and the truth covers columns 3-7: predicted columns 6, 7 are confirmed (4 of 6)
    assert s["dyn_precision"] == (4.0, 6.0)
    # the union holds 10 cells; the 2 shared ones have no error, the 8 others an error of 1
    assert s["dyn_mse"] == (8.0, 10.0)


def test_a_one_cell_shift_is_recalled_and_precise_in_full():
    for dr, dc in ((0, 1), (1, 0), (1, 1), (-1, -1)):
        s = scores(grid(block(5 + dr, 4 + dc)), grid(block(5, 4)))
        assert s["dyn_recall"] == (6.0, 6.0) and s["dyn_precision"] == (6.0, 6.0)
        assert s["dyn_mse"][0] > 0  # the MSE still sees the offset
    # two cells off is no longer within one cell
    s = scores(grid([(5, 6)]), grid([(5, 4)]))
    assert s["dyn_recall"] == (0.0, 1.0) and s["dyn_precision"] == (0.0, 1.0)


def test_threshold_at_one_half_and_the_mse_weighs_the_probabilities():
    truth = grid([(2, 2)], value=0.5)  # exactly 0.5 is dynamic
    pred = grid([(2, 2)], value=0.25)  # below: not dynamic, but its G is still compared
    s = scores(pred, truth)
    assert s["dyn_recall"] == (0.0, 1.0) and s["dyn_precision"] == (0.0, 0.0)
    assert s["dyn_mse"] == (pytest.approx(0.0625), 1.0)


def test_empty_truth_and_empty_prediction_give_zero_terms_not_nan():
    empty, blob = grid(), grid(block(3, 3))
    both_empty = scores(empty, empty)
    assert both_empty == {"dyn_mse": (0.0, 0.0), "dyn_recall": (0.0, 0.0), "dyn_precision": (0.0, 0.0)}
    invented = scores(blob, empty)  # nothing to recall; every predicted cell a false alarm
    assert invented["dyn_recall"] == (0.0, 0.0) and invented["dyn_precision"] == (0.0, 6.0)
    assert invented["dyn_mse"] == (6.0, 6.0)
    lost = scores(empty, blob)  # nothing claimed; every true cell missed
    assert lost["dyn_recall"] == (0.0, 6.0) and lost["dyn_precision"] == (0.0, 0.0)


def test_only_cells_inside_the_common_region_count():
    mask = torch.ones(H, W, dtype=torch.bool)
    mask[:, 6:] = False
    # the prediction's cells outside the region neither confirm nor are confirmed
    s = scores(grid(block(5, 6)), grid(block(5, 4)), mask)
    # truth columns 4, 5 are inside (4 cells); the prediction's columns 6-8 are all outside, so
    # column 5 is not recalled by column 6 and nothing is claimed
    assert s["dyn_recall"] == (0.0, 4.0)
    assert s["dyn_precision"] == (0.0, 0.0)
    assert s["dyn_mse"] == (4.0, 4.0)


def test_dilation_is_the_3x3_neighbourhood_and_batched():
    cells = torch.zeros(2, 3, H, W, dtype=torch.bool)
    cells[1, 2, 0, 0] = True
    out = within_one_cell(cells)
    assert out.shape == cells.shape and out.sum() == 4  # the corner cell's neighbourhood is 2 x 2
    assert out[1, 2, :2, :2].all() and not out[0].any()


def test_evaluation_writes_the_moving_scores_per_horizon_with_intervals():
    # a 2 x 2 agent moving one cell a frame to the right: persistence keeps it where it was
    n, t, fin, fout = 3, 6, 2, 4
    frames = np.zeros((n, t, 3, H, W), np.uint8)
    for k in range(t):
        frames[:, k, 1, 4:6, 2 + k:4 + k] = 255
    masks = np.ones((n, t, H, W), bool)
    terms = evaluate_sequences(lambda x: x[:, -1:].expand(-1, fout, -1, -1, -1), frames, masks, fin, fout,
                               lpips_net=None)
    out = summarise(terms, 0.1, samples=50, seed=0)
    # horizon 1: one cell off, all recalled; horizon 2: two cells off, the near column of the two
    # within one cell of the prediction's far column; later: none
    assert out["dyn_recall"]["per_horizon"] == [1.0, 0.5, 0.0, 0.0]
    assert out["dyn_precision"]["per_horizon"] == [1.0, 0.5, 0.0, 0.0]
    assert out["dyn_recall"]["mean"] == pytest.approx(0.375)
    assert out["dyn_recall"]["ci95"] == [pytest.approx(0.375), pytest.approx(0.375)]  # the same in every window
    assert out["dyn_mse"]["per_horizon"][0] == pytest.approx(4 / 6)  # union of 6 cells, 4 of them wrong
    header, rows = per_frame_table(terms, 0.1)
    assert header[-5:-2] == ["dyn_mse", "dyn_recall", "dyn_precision"]
    assert rows[:4, header.index("dyn_recall")].tolist() == [1.0, 0.5, 0.0, 0.0]
