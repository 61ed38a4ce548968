"""Property-based mutations of a dataroot and of the params file, through `allogrid grids`.

Whatever is done to the tables (types, NaN and infinities, dangling and duplicated tokens,
reordered chains, dropped fields and records), to the point files (empty, truncated,
garbage) or to the params file (types, YAML anchors and tags, other encodings), the command
ends either in success with a grid file that passes the grid-file check, or in exit 2 with a
one-line error: never a traceback.

`make test` runs a fixed, bounded set of cases (``derandomize``); more on demand:

    ALLOGRID_FUZZ_EXAMPLES=500 make test PYTEST_ARGS="tests/test_fuzz_readers.py"
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allogrid import cli
from allogrid.grids import storage
from synth_fixtures import make_tiny_dataroot

TEST = "synth-test-0000"
EXAMPLES = int(os.environ.get("ALLOGRID_FUZZ_EXAMPLES", "0")) or 30
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                derandomize="ALLOGRID_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# the tables a grid job reads, weighted towards the large ones a scene's chain runs through
TABLES = ["sample_data", "sample_data", "ego_pose", "ego_pose", "sample", "scene", "sample_annotation",
          "calibrated_sensor", "sensor", "instance", "category", "log", "map"]
BAD_VALUES = st.one_of(
    st.none(), st.booleans(), st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")),
    st.integers(-(10**20), 10**20), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
    st.just("nowhere"), st.just(""), st.just([]), st.just({}), st.just([1.0, 2.0]),
    st.lists(st.floats(allow_nan=True), min_size=3, max_size=4),
)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    params = make_tiny_dataroot(root)
    params["sequence"].update(frames_in=3, frames_out=4, warmup_s=0.5, window_stride=8)
    params["grids"]["resolution_m"] = 1.0
    params["grids"]["filter"]["particles"] = 2000
    return root, params


def _copy(base) -> tuple[Path, Path, dict]:
    root, params = base
    work = Path(tempfile.mkdtemp(dir=root))
    src = Path(params["dataset"]["root"])
    shutil.copytree(src, work / "synth", copy_function=os.link)
    params = json.loads(json.dumps(params))
    params["dataset"]["root"] = str(work / "synth")
    return work, work / "synth" / params["dataset"]["version"], params


def _rewrite(path: Path, data: bytes) -> None:
    path.unlink()  # a hard link of the shared dataroot: never write through it
    path.write_bytes(data)


def _scene_lidar_files(version_dir: Path) -> list[str]:
    rows = json.loads((version_dir / "sample_data.json").read_text())
    return [r["filename"] for r in rows if TEST in r["filename"]]


# ---- mutations: each takes (version_dir, params) and the values hypothesis drew --------------

def set_field(version_dir, params, table, row, field, value):
    rows = json.loads((version_dir / f"{table}.json").read_text())
    if rows:
        record = rows[row % len(rows)]
        keys = sorted(record)
        record[keys[field % len(keys)]] = value
    _rewrite(version_dir / f"{table}.json", json.dumps(rows).encode())


def drop_field(version_dir, params, table, row, field):
    rows = json.loads((version_dir / f"{table}.json").read_text())
    if rows:
        record = rows[row % len(rows)]
        record.pop(sorted(record)[field % len(record)])
    _rewrite(version_dir / f"{table}.json", json.dumps(rows).encode())


def reshape_table(version_dir, params, table, row, how, seed):
    import random

    rows = json.loads((version_dir / f"{table}.json").read_text())
    if rows:
        k = row % len(rows)
        if how == "drop":
            rows.pop(k)
        elif how == "duplicate":
            rows.append(dict(rows[k]))
        elif how == "token-clash":
            rows[k]["token"] = rows[(k + 1) % len(rows)]["token"]
        elif how == "shuffle":
            random.Random(seed).shuffle(rows)
        elif how == "swap-next" and len(rows) > 2 and "next" in rows[k]:
            j = (k + 1 + seed % (len(rows) - 1)) % len(rows)
            rows[k]["next"], rows[j]["next"] = rows[j].get("next"), rows[k]["next"]
    _rewrite(version_dir / f"{table}.json", json.dumps(rows).encode())


def damage_encoding(version_dir, params, table, how, cut):
    path = version_dir / f"{table}.json"
    text = path.read_text()
    data = {
        "utf-16": text.encode("utf-16"),
        "bom": b"\xef\xbb\xbf" + text.encode(),
        "latin-1": text.replace('"', "\u00e9\"", 1).encode("latin-1"),
        "truncated": text.encode()[: cut % max(1, len(text))],
        "not-a-list": b'{"token": "x"}',
    }[how]
    _rewrite(path, data)


def damage_points(version_dir, params, which, how, cut, junk):
    files = _scene_lidar_files(version_dir)
    path = version_dir.parent / files[which % len(files)]
    data = path.read_bytes()
    new = {"empty": b"", "truncated": data[: cut % max(1, len(data))], "junk": junk * 20,
           "nan": data[:16] + b"\x00\x00\xc0\x7f" + data[20:]}[how]
    _rewrite(path, new)


def params_value(version_dir, params, section, key, value):
    block = params[section]
    keys = sorted(k for k in block if not isinstance(block[k], dict))
    block[keys[key % len(keys)]] = value


PARAMS_TRICKS = {
    # valid YAML, the same values: anchors and aliases are YAML, not an attack
    "anchor": lambda text: text.replace("grids:\n", "grids: &g\n", 1) + "\nspare: *g\n",
    "python-tag": lambda text: text.replace("seed: 0", "seed: !!python/object/apply:os.getpid []", 1),
    "binary-tag": lambda text: text.replace("seed: 0", "seed: !!binary aGVsbG8=", 1),
    "recursive-alias": lambda text: text + "\nloop: &l [*l]\n",
    "duplicate-key": lambda text: text + "\ndataset: {}\n",
    "not-a-mapping": lambda text: "- " + text.replace("\n", "\n  "),
    "tab-indent": lambda text: text.replace("\n  ", "\n\t", 3),
}


def params_text(version_dir, params, trick):
    params["__text_trick__"] = trick


MUTATIONS = st.one_of(
    st.tuples(st.just(set_field), st.sampled_from(TABLES), st.integers(0, 10**6), st.integers(0, 20), BAD_VALUES),
    st.tuples(st.just(drop_field), st.sampled_from(TABLES), st.integers(0, 10**6), st.integers(0, 20)),
    st.tuples(st.just(reshape_table), st.sampled_from(TABLES), st.integers(0, 10**6),
              st.sampled_from(["drop", "duplicate", "token-clash", "shuffle", "swap-next"]), st.integers(0, 10**6)),
    st.tuples(st.just(damage_encoding), st.sampled_from(TABLES),
              st.sampled_from(["utf-16", "bom", "latin-1", "truncated", "not-a-list"]), st.integers(0, 10**6)),
    st.tuples(st.just(damage_points), st.integers(0, 1000), st.sampled_from(["empty", "truncated", "junk", "nan"]),
              st.integers(0, 10**6), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just(params_value), st.sampled_from(["dataset", "grids", "sequence"]), st.integers(0, 30),
              st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.just([]), st.just({}),
                        st.just(float("nan")), st.just(float("inf")))),
    st.tuples(st.just(params_text), st.sampled_from(sorted(PARAMS_TRICKS))),
)


def _write_params(work: Path, params: dict) -> Path:
    trick = params.pop("__text_trick__", None)
    text = yaml.safe_dump(params, sort_keys=False)
    path = work / "params.yaml"
    path.write_text(PARAMS_TRICKS[trick](text) if trick else text)
    return path


@FUZZ
@given(mutation=MUTATIONS)
def test_a_mutated_dataroot_or_params_file_never_ends_in_a_traceback(base, mutation):
    work, version_dir, params = _copy(base)
    try:
        mutate, *drawn = mutation
        mutate(version_dir, params, *drawn)
        p = _write_params(work, params)
        out = work / "g.npz"
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = cli.main(["grids", "--params", str(p), "--scene", TEST, "--out", str(out), "--device", "cpu"])
        message = [line for line in err.getvalue().splitlines() if ": error: " in line]
        if code == 0:
            storage.read(out)  # the grid file passes the grid-file check
        else:
            assert code == 2, err.getvalue()[-2000:]
            assert len(message) == 1 and "Traceback" not in err.getvalue(), err.getvalue()[-2000:]
            assert not out.exists()
    finally:
        shutil.rmtree(work, ignore_errors=True)
