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


def _record_fsyncs(monkeypatch):
    """The paths os.fsync is called on, in order (each fd's path, read back from /proc)."""
    import os

    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append(os.path.realpath(f"/proc/self/fd/{fd}"))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return synced


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self/fd"), reason="needs /proc to name an fd's file")
def test_a_file_is_on_the_disk_before_its_rename_and_the_rename_after(tmp_path, monkeypatch):
    synced = _record_fsyncs(monkeypatch)
    out = tmp_path / "a.txt"
    with atomic_path(out) as tmp:
        tmp.write_text("x")
        partial = str(tmp.resolve())
    # the temporary file's data first (under its own name: it was not renamed yet), then its folder
    assert synced == [partial, str(tmp_path.resolve())]


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self/fd"), reason="needs /proc to name an fd's file")
def test_every_file_and_folder_of_a_folder_output_is_on_the_disk(tmp_path, monkeypatch):
    synced = _record_fsyncs(monkeypatch)
    out = tmp_path / "d"
    with atomic_path(out, directory=True) as tmp:
        (tmp / "sub").mkdir()
        (tmp / "sub" / "f").write_text("1")
        (tmp / "g").write_text("2")
        partial = tmp.resolve()
    expected = {str(partial / "sub" / "f"), str(partial / "sub"), str(partial / "g"), str(partial)}
    assert set(synced[:-1]) == expected and len(synced) == len(expected) + 1
    assert synced.index(str(partial / "sub" / "f")) < synced.index(str(partial / "sub")) < synced.index(str(partial))
    assert synced[-1] == str(tmp_path.resolve())  # the rename, in the parent folder
    assert (out / "sub" / "f").read_text() == "1"


def test_a_failed_write_syncs_nothing_and_leaves_nothing(tmp_path, monkeypatch):
    synced = _record_fsyncs(monkeypatch)
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "d", directory=True) as tmp:
            (tmp / "f").write_text("half")
            raise RuntimeError
    assert synced == [] and list(tmp_path.iterdir()) == []
