"""The downloader against a real HTTP server on 127.0.0.1 (with Range support and drops)."""

from __future__ import annotations

import hashlib
import http.server
import re
import threading

import pytest

from allogrid.data import download
from allogrid.errors import AllogridError

TABLES = [
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
    "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility",
]
VERSION = "v1.0-mini"


class Server:
    """Files served over HTTP; a file may be set to drop the connection after N bytes once."""

    def __init__(self):
        self.files: dict[str, bytes] = {}
        self.drop_after: dict[str, int] = {}
        self.requests: list[dict] = []
        self.range_support = True
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                name = self.path.split("?")[0].lstrip("/")
                server.requests.append({"path": name, "range": self.headers.get("Range")})
                data = server.files.get(name)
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
                cut = server.drop_after.pop(name, None)
                if cut is not None:
                    # the first response stops midway and the socket goes away
                    self.wfile.write(body[:cut])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(body)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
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


def test_fetch_resumes_a_part_left_by_an_earlier_run(server, tmp_path):
    data = payload()
    server.files["a.bin"] = data
    (tmp_path / "a.bin.part").write_bytes(data[:12345])
    download.fetch(server.url("a.bin"), tmp_path / "a.bin", sha256=sha(data))
    assert server.requests[0]["range"] == "bytes=12345-"
    assert (tmp_path / "a.bin").read_bytes() == data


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


def test_redact_drops_signature():
    assert "secret" not in download.redact("https://x.org/a.tgz?Signature=secret&Expires=1")
