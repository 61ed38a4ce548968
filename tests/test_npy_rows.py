"""Rows of a .npy read with plain reads: the values a memory map gives, named errors for a
damaged file, and resident memory that does not grow with a pass over the whole array."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from allogrid.errors import AllogridError
from allogrid.npy import NpyRows


@pytest.fixture
def array_file(tmp_path):
    array = np.random.default_rng(1).integers(0, 255, size=(9, 4, 3, 5), dtype=np.uint8)
    np.save(tmp_path / "a.npy", array)
    return tmp_path / "a.npy", array


def test_rows_and_axes_index_as_the_array_does(array_file):
    path, array = array_file
    rows = NpyRows(path, "a test array")
    assert (rows.shape, rows.dtype, rows.ndim, len(rows)) == (array.shape, array.dtype, 4, 9)
    for key in (slice(2, 7), slice(None), slice(7, 2), slice(1, 9, 3), slice(None, None, -2), 4, -1,
                [0, 5], np.array([8, 1]), (slice(3, 6), slice(None, 2)), ([2, 4], slice(1, 3), 0), (5, 1)):
        np.testing.assert_array_equal(rows[key], array[key], err_msg=f"key {key!r}")
    got = rows[0:3]
    got[0] = 0  # a new, writable array: the file is untouched
    np.testing.assert_array_equal(rows[0], array[0])
    assert [s for s, _ in rows.blocks(4)] == [0, 4, 8]
    np.testing.assert_array_equal(np.concatenate([b for _, b in rows.blocks(4)]), array)
    with pytest.raises(IndexError, match="row 9 of"):
        rows[9]


def test_damaged_files_are_named(tmp_path, array_file):
    path, _ = array_file
    short = tmp_path / "short.npy"
    short.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(AllogridError, match=r"short.npy is truncated .*expected frames"):
        NpyRows(short, "frames")
    (tmp_path / "text.npy").write_text("not an array")
    with pytest.raises(AllogridError, match=r"text.npy is not a .npy array file.*expected frames"):
        NpyRows(tmp_path / "text.npy", "frames")
    with pytest.raises(AllogridError, match=r"missing.npy is missing \(expected frames\)"):
        NpyRows(tmp_path / "missing.npy", "frames")
    np.save(tmp_path / "f.npy", np.asfortranarray(np.zeros((3, 4))))
    with pytest.raises(AllogridError, match="Fortran-ordered"):
        NpyRows(tmp_path / "f.npy", "frames")


def test_a_pass_over_the_array_keeps_resident_memory_flat(tmp_path):
    # 384 MB read in blocks of 8 MB: a memory map would keep every page read resident
    np.lib.format.open_memmap(tmp_path / "big.npy", mode="w+", dtype=np.uint8, shape=(384, 1024, 1024)).flush()
    script = textwrap.dedent(f"""
        import resource
        from allogrid.npy import NpyRows
        rows = NpyRows({str(tmp_path / "big.npy")!r}, "a big array")
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        total = sum(int(block[:, 0, 0].sum()) for _, block in rows.blocks(8))
        print(before, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, total)
    """)
    before_kb, after_kb, total = map(int, subprocess.check_output([sys.executable, "-c", script], text=True).split())
    assert total == 0
    assert after_kb - before_kb < 64 * 1024, f"peak grew by {(after_kb - before_kb) / 1024:.0f} MB reading 384 MB"


def test_the_training_batches_are_the_rows_sampled_in_their_order(tmp_path):
    # the training reads train_<size>.npy through NpyRows: a batch is its rows in the order
    # the sampler drew them (read in file order), the frames cut to the run's horizon
    import torch

    from allogrid.training.trainer import _batch, load_windows

    array = np.random.default_rng(2).integers(0, 255, size=(6, 5, 3, 4, 4), dtype=np.uint8)
    np.save(tmp_path / "train_4.npy", array)
    windows = load_windows(tmp_path / "train_4.npy", 4, 4)
    assert isinstance(windows, NpyRows)
    rows = np.array([4, 0, 5, 2])
    got = _batch(windows, rows, 4, torch.device("cpu"))
    np.testing.assert_array_equal(got.numpy(), array[rows, :4].astype(np.float32) / 255.0)
    with pytest.raises(AllogridError, match="expected uint8 \\(N, T, 3, 8, 8\\)"):
        load_windows(tmp_path / "train_4.npy", 4, 8)
