import pytest

from allogrid.atomic import atomic_path


def test_success_replaces(tmp_path):
    out = tmp_path / "a.txt"
    with atomic_path(out) as tmp:
        tmp.write_text("x")
        assert not out.exists()
    assert out.read_text() == "x"
    assert list(tmp_path.iterdir()) == [out]


def test_failure_leaves_nothing(tmp_path):
    out = tmp_path / "a.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(out) as tmp:
            tmp.write_text("half")
            raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_directory(tmp_path):
    out = tmp_path / "d"
    with atomic_path(out, directory=True) as tmp:
        (tmp / "f").write_text("1")
    assert (out / "f").read_text() == "1"
