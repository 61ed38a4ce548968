"""The downloader against a real HTTP server on 127.0.0.1 (with Range support and drops)."""

from __future__ import annotations

import hashlib
import http.server
import io
import json
import re
import tarfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from allogrid.data import download, nuscenes_dataroot, unpack
from allogrid.errors import AllogridError

TABLES = [
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
    "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility",
]
VERSION = "v1.0-mini"
N_POINTS = 2000


class Server:
    """Files served over HTTP; a file may be set to drop the connection after N bytes once."""

    def __init__(self):
        self.files: dict[str, bytes] = {}
        self.drop_after: dict[str, int] = {}
        self.stall_after: dict[str, int] = {}
        self.fail_status: dict[str, int] = {}
        self.requests: list[dict] = []
        self.range_support = True
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                name = self.path.split("?")[0].lstrip("/")
                server.requests.append({"path": name, "range": self.headers.get("Range")})
                if name.startswith("redirect/"):
                    # like nuscenes.org handing the request on to its CDN
                    self.send_response(302)
                    self.send_header("Location", "/" + name.removeprefix("redirect/"))
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                data = server.files.get(name)
                status = server.fail_status.pop(name, None)
                if status is not None:
                    self.send_error(status)
                    return
                if data is None:
                    self.send_error(404)
                    return
                start = 0
                m = re.fullmatch(r"bytes=(\d+)-", self.headers.get("Range") or "")
                if m and server.range_support:
                    start = int(m.group(1))
                    if start >= len(data):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(data)}")
                        self.send_header("Content-Length", "0")
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                else:
                    self.send_response(200)
                body = data[start:]
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                stall = server.stall_after.pop(name, None)
                if stall is not None:
                    # bytes stop coming but the socket stays open, as on a dead route
                    self.wfile.write(body[:stall])
                    self.wfile.flush()
                    time.sleep(0.5)
                    self.close_connection = True
                    return
                cut = server.drop_after.pop(name, None)
                if cut is not None:
                    # the first response stops midway and the socket goes away
                    self.wfile.write(body[:cut])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(body)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.httpd.server_port}/{name}"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def payload(n: int = 300_000) -> bytes:
    return bytes((i * 7919) % 251 for i in range(n))


# ----------------------------------------------------------------------------- fetch


def test_fetch_http_verifies(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    digest = download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data), size=len(data))
    assert digest == sha(data)
    assert (tmp_path / "a.bin").read_bytes() == data
    assert not (tmp_path / "a.bin.part").exists()


def test_fetch_resumes_after_dropped_connection(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    server.drop_after["a.bin"] = 100_000
    digest = download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data), backoff_s=0)
    assert digest == sha(data)
    assert (tmp_path / "a.bin").read_bytes() == data
    assert [r["range"] for r in server.requests] == [None, "bytes=100000-"]


def test_fetch_resumes_through_a_redirect(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    server.drop_after["a.bin"] = 70_000
    download.fetch(server.url("redirect/a.bin"), tmp_path / "a.bin", sha256=sha(data), backoff_s=0)
    assert [(r["path"], r["range"]) for r in server.requests] == [
        ("redirect/a.bin", None), ("a.bin", None),
        ("redirect/a.bin", "bytes=70000-"), ("a.bin", "bytes=70000-")]


def test_fetch_resumes_after_a_stalled_connection(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    server.stall_after["a.bin"] = 40_000
    download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data), timeout_s=0.1, backoff_s=0)
    assert [r["range"] for r in server.requests] == [None, "bytes=40000-"]


def test_fetch_retries_a_server_error(server, tmp_path):
    data = payload(1000)
    server.files["a.bin"] = data
    server.fail_status["a.bin"] = 503
    assert download.fetch(server.url("a.bin"), tmp_path / "a.bin", backoff_s=0) == sha(data)
    assert len(server.requests) == 2


def test_fetch_resumes_a_part_left_by_an_earlier_run(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    (tmp_path / "a.bin.part").write_bytes(data[:12345])
    download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data))
    assert server.requests[0]["range"] == "bytes=12345-"
    assert (tmp_path / "a.bin").read_bytes() == data


def test_fetch_completes_a_part_that_holds_every_byte(server, tmp_path):
    data = payload(1000)
    server.files["a.bin"] = data
    (tmp_path / "a.bin.part").write_bytes(data)  # killed between the last byte and the rename
    assert download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data)) == sha(data)
    assert [r["range"] for r in server.requests] == ["bytes=1000-"]


def test_fetch_restarts_when_server_ignores_range(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    server.range_support = False
    server.drop_after["a.bin"] = 50_000
    digest = download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data), backoff_s=0)
    assert digest == sha(data)
    assert len(server.requests) == 2


def test_fetch_checksum_mismatch_names_both(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    wrong = "0" * 64
    with pytest.raises(AllogridError, match=f"sha256 mismatch: expected {wrong}, got {sha(data)}"):
        download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=wrong)
    assert list(tmp_path.iterdir()) == []


def test_fetch_size_mismatch_is_truncated(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    with pytest.raises(AllogridError, match=f"truncated: expected {len(data) + 10} bytes, got {len(data)}"):
        download.fetch(server.url("a.bin"), tmp_path / "a.bin", size=len(data) + 10)
    assert not (tmp_path / "a.bin").exists()


def test_fetch_gives_up_after_retries_and_keeps_part(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    server.drop_after["a.bin"] = 1000
    with pytest.raises(AllogridError, match="URL unreachable.*after 1 attempts"):
        download.fetch(server.url("a.bin"), tmp_path / "a.bin", retries=0, backoff_s=0)
    assert not (tmp_path / "a.bin").exists()
    assert (tmp_path / "a.bin.part").stat().st_size == 1000


def test_fetch_404_is_unreachable_without_retry(server, tmp_path):
    with pytest.raises(AllogridError, match="URL unreachable.*HTTP 404"):
        download.fetch(server.url("missing.tgz?Signature=secret"), tmp_path / "m.tgz", backoff_s=0)
    assert len(server.requests) == 1


def test_fetch_refused_connection_is_unreachable(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(AllogridError, match="URL unreachable"):
        download.fetch(f"http://127.0.0.1:{port}/x.tgz", tmp_path / "x.tgz", retries=1, backoff_s=0)


def test_fetch_local_path_copies_and_verifies(tmp_path):
    data = payload(5000)
    src = tmp_path / "src.bin"
    src.write_bytes(data)
    assert download.fetch(src, tmp_path / "out" / "x.bin", sha256=sha(data)) == sha(data)
    assert (tmp_path / "out" / "x.bin").read_bytes() == data
    with pytest.raises(AllogridError, match="sha256 mismatch"):
        download.fetch(src, tmp_path / "out" / "y.bin", sha256="1" * 64)
    assert not (tmp_path / "out" / "y.bin").exists()


def test_fetch_existing_dest_is_verified_not_refetched(server, tmp_path):
    data = payload(1000)
    (tmp_path / "a.bin").write_bytes(data)
    assert download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data)) == sha(data)
    assert server.requests == []


def test_fetch_replaces_a_bad_existing_dest(server, tmp_path):
    data = payload(1000)
    server.files["a.bin"] = data
    (tmp_path / "a.bin").write_bytes(data[:500])
    assert download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data)) == sha(data)
    assert (tmp_path / "a.bin").read_bytes() == data


def test_fetch_never_deletes_a_bad_source_that_is_dest(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"x")
    with pytest.raises(AllogridError, match="sha256 mismatch"):
        download.fetch(tmp_path / "a.bin", tmp_path / "a.bin", sha256="0" * 64)
    assert (tmp_path / "a.bin").read_bytes() == b"x"


def test_redact_drops_signature():
    assert "secret" not in download.redact("https://x.org/a.tgz?Signature=secret&Expires=1")


# ----------------------------------------------------------------------------- dataroot


def nuscenes_tgz(path: Path, version: str = VERSION, wrap: str | None = None) -> bytes:
    """A tiny dataroot archive shaped like nuScenes': 13 tables, a keyframe and a sweep."""
    lidar = [f"samples/LIDAR_TOP/n000__LIDAR_TOP__{1000}.pcd.bin",
             f"sweeps/LIDAR_TOP/n000__LIDAR_TOP__{1050}.pcd.bin"]
    tables = {t: [] for t in TABLES}
    tables["scene"] = [{"token": "s0", "name": "scene-0001", "nbr_samples": 1}]
    tables["sample"] = [{"token": "k0", "scene_token": "s0", "timestamp": 1000}]
    tables["map"] = [{"token": "m0", "filename": "maps/map.png", "log_tokens": ["l0"]}]
    tables["sample_data"] = [
        {"token": f"sd{i}", "filename": f, "is_key_frame": i == 0, "timestamp": 1000 + 50 * i}
        for i, f in enumerate(lidar)
    ] + [{"token": "cam", "filename": "samples/CAM_FRONT/x.jpg", "is_key_frame": True}]
    # (N, 5) float32 x, y, z, intensity, ring as in a .pcd.bin; noise so the archive has some size
    points = np.random.default_rng(0).normal(0, 20, (N_POINTS, 5)).astype(np.float32).tobytes()
    files = {f"{version}/{t}.json": json.dumps(r).encode() for t, r in tables.items()}
    files.update({f: points for f in lidar})
    files["maps/map.png"] = b"\x89PNG\r\n\x1a\n"
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(f"{wrap}/{name}" if wrap else name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    path.write_bytes(buf.getvalue())
    return buf.getvalue()


def params_for(root: Path, version: str = VERSION, **download_keys):
    dataset = {"source": "nuscenes", "version": version, "root": str(root)}
    dl = {"mini_url": "http://127.0.0.1:9/unused.tgz", "mini_sha256": None, "archives": [],
          "min_free_gb": 0, "keep_archives": False, "retries": 2, "timeout_s": 10}
    dl.update(download_keys)
    return dataset, dl


def prepare(dataset, dl):
    return nuscenes_dataroot.prepare(dataset, dl, backoff_s=0)


def test_mini_by_url_resumes_and_completes(server, tmp_path):
    data = nuscenes_tgz(tmp_path / "mini.tgz")
    server.files["v1.0-mini.tgz"] = data
    server.drop_after["v1.0-mini.tgz"] = len(data) // 2
    root = tmp_path / "nuscenes"
    summary = prepare(*params_for(root, mini_url=server.url("v1.0-mini.tgz?Signature=SECRET")))
    assert [r["range"] for r in server.requests] == [None, f"bytes={len(data) // 2}-"]
    assert summary["versions"][VERSION] == {"scenes": 1, "samples": 1, "lidar_files": 2}
    assert (root / VERSION / ".complete").is_file()
    assert (root / "sweeps/LIDAR_TOP/n000__LIDAR_TOP__1050.pcd.bin").stat().st_size == N_POINTS * 5 * 4
    manifest = json.loads((root / "manifest.json").read_text())
    [entry] = manifest["archives"]
    assert entry["sha256"] == sha(data) and entry["size"] == len(data)
    assert entry["source"] == server.url("v1.0-mini.tgz") + "?<redacted>" and entry["fetched_utc"]
    assert not (root / ".downloads" / "v1.0-mini.tgz").exists()  # keep_archives: false
    assert not list(root.glob(".unpack-*"))


def test_the_13_nuscenes_tables_are_required():
    assert len(TABLES) == 13 and set(TABLES) == set(nuscenes_dataroot.TABLES)


def test_existing_root_is_validated_not_downloaded(server, tmp_path):
    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz")
    unpack.unpack(tmp_path / "a.tgz", root)
    summary = prepare(*params_for(root, mini_url=server.url("v1.0-mini.tgz")))
    assert server.requests == [] and summary["downloaded"] == []
    assert (root / VERSION / ".complete").is_file()


def test_trainval_from_local_paths_with_test_version(tmp_path):
    root = tmp_path / "nuscenes"
    a = tmp_path / "v1.0-trainval_meta.tgz"
    b = tmp_path / "v1.0-test_meta.tgz"
    da = nuscenes_tgz(a, "v1.0-trainval")
    nuscenes_tgz(b, "v1.0-test", wrap="nuscenes")  # wrapped in one folder, as a repack may be
    dataset, dl = params_for(root, "v1.0-trainval", archives=[
        {"path": str(a), "sha256": sha(da), "size": len(da)}, {"path": str(b)}])
    dataset["test_version"] = "v1.0-test"
    summary = prepare(dataset, dl)
    assert set(summary["versions"]) == {"v1.0-trainval", "v1.0-test"}
    assert (root / "v1.0-test" / ".complete").is_file() and (root / "v1.0-trainval" / ".complete").is_file()
    assert a.is_file() and b.is_file()  # the user's own archives are never deleted
    names = [e["name"] for e in json.loads((root / "manifest.json").read_text())["archives"]]
    assert names == [a.name, b.name]
    # a second run finds everything complete and unpacks nothing
    assert prepare(dataset, dl)["downloaded"] == []


def test_truncated_archive_is_rejected_and_leaves_no_dataroot(tmp_path):
    data = nuscenes_tgz(tmp_path / "full.tgz")
    bad = tmp_path / "v1.0-trainval01_blobs.tgz"
    bad.write_bytes(data[: len(data) * 2 // 3])
    root = tmp_path / "nuscenes"
    with pytest.raises(AllogridError, match=f"archive {re.escape(str(bad))} is truncated or corrupt"):
        prepare(*params_for(root, "v1.0-trainval", archives=[{"path": str(bad)}]))
    assert not (root / "v1.0-trainval").exists()
    assert not list(root.glob(".unpack-*"))


def test_corrupt_archive_is_rejected(tmp_path):
    data = bytearray(nuscenes_tgz(tmp_path / "full.tgz"))
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)  # zeroed run inside the deflate stream
    bad = tmp_path / "corrupt.tgz"
    bad.write_bytes(bytes(data))
    with pytest.raises(AllogridError, match="corrupt.tgz is truncated or corrupt"):
        unpack.unpack(bad, tmp_path / "root")
    assert not (tmp_path / "root" / VERSION).exists()


def test_not_an_archive_is_rejected(tmp_path):
    bad = tmp_path / "page.tgz"
    bad.write_bytes(b"<html>Access denied</html>" * 40)
    with pytest.raises(AllogridError, match="page.tgz is truncated or corrupt"):
        unpack.unpack(bad, tmp_path / "root")


def test_unsafe_member_path_is_rejected(tmp_path):
    bad = tmp_path / "evil.tar"
    with tarfile.open(bad, "w") as tar:
        info = tarfile.TarInfo("../outside.txt")
        info.size = 1
        tar.addfile(info, io.BytesIO(b"x"))
    with pytest.raises(AllogridError, match="evil.tar"):
        unpack.unpack(bad, tmp_path / "root")
    assert not (tmp_path / "outside.txt").exists()


def test_checksum_mismatch_of_a_url_archive(server, tmp_path):
    data = nuscenes_tgz(tmp_path / "mini.tgz")
    server.files["v1.0-mini.tgz"] = data
    root = tmp_path / "nuscenes"
    dataset, dl = params_for(root, mini_url=server.url("v1.0-mini.tgz"), mini_sha256="ab" * 32)
    with pytest.raises(AllogridError, match=f"expected {'ab' * 32}, got {sha(data)}"):
        prepare(dataset, dl)
    assert not (root / VERSION).exists()
    assert not list((root / ".downloads").iterdir())


def test_checksum_mismatch_of_a_local_archive(tmp_path):
    a = tmp_path / "v1.0-test_blobs.tgz"
    nuscenes_tgz(a, "v1.0-test")
    with pytest.raises(AllogridError, match="v1.0-test_blobs.tgz: sha256 mismatch"):
        prepare(*params_for(tmp_path / "r", "v1.0-test", archives=[{"path": str(a), "sha256": "0" * 64}]))


def test_too_little_disk(monkeypatch, tmp_path):
    import shutil

    a = tmp_path / "v1.0-test_blobs.tgz"
    nuscenes_tgz(a, "v1.0-test")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(100 * 10**9, 99 * 10**9, 10**9))
    dataset, dl = params_for(tmp_path / "r", "v1.0-test", archives=[{"path": str(a)}], min_free_gb=5)
    with pytest.raises(AllogridError, match=r"too little disk space .*needed 5\.0 GB, free 1\.0 GB"):
        prepare(dataset, dl)


def test_disk_check_counts_twice_the_announced_archive_sizes(monkeypatch, tmp_path):
    import shutil

    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(100 * 10**9, 70 * 10**9, 30 * 10**9))
    archives = [{"url": "http://127.0.0.1:9/v1.0-trainval01_blobs.tgz", "size": 20 * 10**9}]
    with pytest.raises(AllogridError, match=r"needed 40\.0 GB, free 30\.0 GB"):
        prepare(*params_for(tmp_path / "r", "v1.0-trainval", archives=archives, min_free_gb=1))


def test_interrupted_unpack_leaves_no_complete_and_a_rerun_repairs(monkeypatch, tmp_path):
    a = tmp_path / "v1.0-mini.tgz"
    nuscenes_tgz(a)
    root = tmp_path / "nuscenes"
    dataset, dl = params_for(root, mini_url=a.as_uri())
    real_replace = unpack.os.replace
    moves = []

    def dying_replace(src, dst):
        if unpack.TMP_PREFIX in str(src):
            moves.append(src)
            if len(moves) == 2:  # the merge is cut off after its first move
                raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(unpack.os, "replace", dying_replace)
    with pytest.raises(KeyboardInterrupt):
        prepare(dataset, dl)
    assert not (root / VERSION / ".complete").exists()
    assert not list(root.glob(".unpack-*"))
    monkeypatch.setattr(unpack.os, "replace", real_replace)
    summary = prepare(dataset, dl)
    assert summary["downloaded"] == [a.name] and (root / VERSION / ".complete").is_file()


def test_the_unpacked_files_are_on_the_disk_before_their_renames_and_the_renames_after(monkeypatch, tmp_path):
    """A power cut after an unpack leaves no published file empty: the file systems are synced
    before the first move into the dataroot, and each folder moved into after its moves."""
    import os

    a = tmp_path / "v1.0-mini.tgz"
    nuscenes_tgz(a)
    root = tmp_path / "nuscenes"
    events = []
    real_replace, real_fsync = unpack.os.replace, os.fsync

    def replace(src, dst):
        events.append(("replace", Path(dst)))
        real_replace(src, dst)

    def fsync(fd):
        events.append(("fsync", Path(os.path.realpath(f"/proc/self/fd/{fd}"))))
        real_fsync(fd)

    monkeypatch.setattr(unpack.os, "replace", replace)
    monkeypatch.setattr(unpack.os, "sync", lambda: events.append(("sync", None)))
    monkeypatch.setattr(os, "fsync", fsync)
    unpack.unpack(a, root)
    kinds = [kind for kind, _ in events]
    assert kinds[0] == "sync" and "replace" in kinds
    # every folder a file was moved into is flushed after its last move into it
    for folder in {dst.parent for kind, dst in events if kind == "replace"}:
        last_move = max(i for i, (kind, dst) in enumerate(events) if kind == "replace" and dst.parent == folder)
        assert any(kind == "fsync" and path == folder.resolve() for kind, path in events[last_move:]), folder
    assert (root / VERSION / "scene.json").is_file()


def test_interrupted_download_leaves_no_complete(server, tmp_path):
    data = nuscenes_tgz(tmp_path / "mini.tgz")
    server.files["v1.0-mini.tgz"] = data
    server.drop_after["v1.0-mini.tgz"] = 100
    root = tmp_path / "nuscenes"
    with pytest.raises(AllogridError, match="URL unreachable"):
        prepare(*params_for(root, mini_url=server.url("v1.0-mini.tgz"), retries=0))
    assert not (root / VERSION).exists()
    # the next run resumes the .part file
    prepare(*params_for(root, mini_url=server.url("v1.0-mini.tgz")))
    assert server.requests[-1]["range"] == "bytes=100-"
    assert (root / VERSION / ".complete").is_file()


def test_missing_root_without_archives(tmp_path):
    with pytest.raises(AllogridError, match="no nuScenes dataroot there .*download.archives is empty"):
        prepare(*params_for(tmp_path / "nowhere", "v1.0-trainval"))


def test_wrong_version_lists_valid_ones(tmp_path):
    with pytest.raises(AllogridError, match="v1.0-mini, v1.0-trainval, v1.0-test"):
        prepare(*params_for(tmp_path, "v1.0-trianval"))


def test_synth_source_points_to_synth(tmp_path):
    dataset, dl = params_for(tmp_path)
    dataset["source"] = "synth"
    with pytest.raises(AllogridError, match="dataset.source is synth: run allogrid synth"):
        prepare(dataset, dl)


def test_missing_lidar_file_is_named(tmp_path):
    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz", "v1.0-trainval")
    unpack.unpack(tmp_path / "a.tgz", root)
    (root / "sweeps/LIDAR_TOP/n000__LIDAR_TOP__1050.pcd.bin").unlink()
    with pytest.raises(AllogridError, match="1 of 2 LIDAR_TOP files .*n000__LIDAR_TOP__1050"):
        prepare(*params_for(root, "v1.0-trainval"))
    assert not (root / "v1.0-trainval" / ".complete").exists()


def test_missing_map_file_is_named(tmp_path):
    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz", "v1.0-test")
    unpack.unpack(tmp_path / "a.tgz", root)
    (root / "maps/map.png").unlink()
    with pytest.raises(AllogridError, match="map.json: map file .*map.png is missing"):
        prepare(*params_for(root, "v1.0-test"))


def test_stale_complete_marker_is_removed_when_the_dataroot_breaks(tmp_path):
    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz", "v1.0-test")
    unpack.unpack(tmp_path / "a.tgz", root)
    prepare(*params_for(root, "v1.0-test"))
    assert (root / "v1.0-test" / ".complete").is_file()
    (root / "sweeps/LIDAR_TOP/n000__LIDAR_TOP__1050.pcd.bin").unlink()
    with pytest.raises(AllogridError, match="LIDAR_TOP files"):
        prepare(*params_for(root, "v1.0-test"))
    assert not (root / "v1.0-test" / ".complete").exists()


def test_files_lost_after_unpack_point_at_the_manifest(tmp_path):
    a = tmp_path / "v1.0-mini.tgz"
    nuscenes_tgz(a)
    root = tmp_path / "nuscenes"
    dataset, dl = params_for(root, mini_url=str(a))
    prepare(dataset, dl)
    for f in (root / "sweeps/LIDAR_TOP").iterdir():
        f.unlink()
    with pytest.raises(AllogridError, match="v1.0-mini.tgz counted as unpacked by .*manifest.json"):
        prepare(dataset, dl)


def test_broken_table_is_named(tmp_path):
    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz", "v1.0-test")
    unpack.unpack(tmp_path / "a.tgz", root)
    (root / "v1.0-test/sample.json").write_text("[{")
    with pytest.raises(AllogridError, match="sample.json: not a readable JSON table"):
        prepare(*params_for(root, "v1.0-test"))


def test_cli_download_on_existing_root(tmp_path):
    import yaml

    from allogrid import cli

    root = tmp_path / "nuscenes"
    nuscenes_tgz(tmp_path / "a.tgz", "v1.0-test")
    unpack.unpack(tmp_path / "a.tgz", root)
    p = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())
    p["dataset"].update(source="nuscenes", version="v1.0-test", root=str(root))
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p))
    out = tmp_path / "dataset.json"
    assert cli.main(["download", "--params", str(tmp_path / "params.yaml"), "--out", str(out)]) == 0
    assert (root / "v1.0-test" / ".complete").is_file()
    assert json.loads(out.read_text())["versions"]["v1.0-test"]["scenes"] == 1
    p["dataset"]["source"] = "synth"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(p))
    assert cli.main(["download", "--params", str(tmp_path / "params.yaml")]) == 2
