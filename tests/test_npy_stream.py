"""The sequences stage's streaming .npy writer: the bytes np.save writes, every row or an
error, and resident memory that does not grow with what it writes."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from allogrid.errors import AllogridError
from allogrid.npy import NpyRowWriter


@pytest.mark.parametrize("dtype", [np.uint8, np.float16, bool])
def test_blocks_of_rows_give_the_bytes_of_np_save(tmp_path, dtype):
    rng = np.random.default_rng(0)
    array = (rng.random((7, 3, 5, 4)) * 200).astype(dtype)
    with NpyRowWriter(tmp_path / "streamed.npy", dtype, array.shape) as out:
        out.write(array[:2])
        out.write(array[2:3].astype(np.float32))  # cast on the way, as an assignment into the array would
        out.write(array[3:])
    np.save(tmp_path / "saved.npy", array)
    assert (tmp_path / "streamed.npy").read_bytes() == (tmp_path / "saved.npy").read_bytes()
    np.testing.assert_array_equal(np.load(tmp_path / "streamed.npy"), array)


def test_missing_or_extra_rows_and_wrong_shapes_are_named(tmp_path):
    out = NpyRowWriter(tmp_path / "short.npy", np.uint8, (4, 2))
    out.write(np.zeros((3, 2), np.uint8))
    with pytest.raises(AllogridError, match="3 of its 4 rows were written"):
        out.close()
    with NpyRowWriter(tmp_path / "over.npy", np.uint8, (2, 2)) as over:
        with pytest.raises(AllogridError, match="3 rows written to an array of 2"):
            over.write(np.zeros((3, 2), np.uint8))
        with pytest.raises(AllogridError, match=r"rows of shape \(3,\) for an array of rows \(2,\)"):
            over.write(np.zeros((1, 3), np.uint8))
        over.write(np.zeros((2, 2), np.uint8))


def test_resident_memory_stays_flat_while_writing_far_more(tmp_path):
    # 384 MB written in blocks of 8 MB: through a memory map every written page would stay
    # resident (the peak would pass 384 MB); written plainly the peak stays near one block
    script = textwrap.dedent(f"""
        import resource, numpy as np
        from allogrid.npy import NpyRowWriter
        block = np.ones((8, 1024, 1024), np.uint8)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with NpyRowWriter({str(tmp_path / "big.npy")!r}, np.uint8, (384, 1024, 1024)) as out:
            for _ in range(48):
                out.write(block)
        print(before, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    """)
    before_kb, after_kb = map(int, subprocess.check_output([sys.executable, "-c", script], text=True).split())
    assert (tmp_path / "big.npy").stat().st_size > 384 * 2**20
    assert after_kb - before_kb < 64 * 1024, f"peak grew by {(after_kb - before_kb) / 1024:.0f} MB writing 384 MB"
