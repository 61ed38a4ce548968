import copy
from pathlib import Path

import pytest
import yaml

from allogrid import params
from allogrid.errors import AllogridError

ROOT = Path(__file__).resolve().parents[1]


def default():
    return yaml.safe_load((ROOT / "params.yaml").read_text())


def test_default_params_are_valid():
    params.load(ROOT / "params.yaml")


PROFILES = sorted((ROOT / "params").glob("*.yaml"))


def test_default_params_read_as_pyyaml_reads_them():
    # read with libyaml's parser: the same values as PyYAML's pure-Python safe_load
    assert params.load(ROOT / "params.yaml") == default()


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.stem)
def test_profiles_merged_over_the_defaults_are_valid(profile):
    merged = params.load([ROOT / "params.yaml", profile])
    assert merged["report"]["profile"] == profile.stem
    assert merged == params.merge(_base_of(profile), _own_keys(profile))


def _own_keys(profile: Path) -> dict:
    overlay = yaml.safe_load(profile.read_text())
    overlay.pop(params.EXTENDS, None)
    return overlay


def _base_of(profile: Path) -> dict:
    """What ``profile`` is merged over: params.yaml, with the profile it extends merged first."""
    base = yaml.safe_load(profile.read_text()).get(params.EXTENDS)
    return default() if base is None else params.load([ROOT / "params.yaml", profile.parent / f"{base}.yaml"])


def test_a_profile_extends_another_beside_it(tmp_path):
    (tmp_path / "base.yaml").write_text("train:\n  epochs: 7\n  threads: 1\nreport:\n  profile: base\n")
    (tmp_path / "variant.yaml").write_text("extends: base\ntrain:\n  epochs: 2\nreport:\n  profile: variant\n")
    merged = params.load([ROOT / "params.yaml", tmp_path / "variant.yaml"])
    assert (merged["train"]["epochs"], merged["train"]["threads"], merged["report"]["profile"]) == (2, 1, "variant")
    assert params.EXTENDS not in merged


@pytest.mark.parametrize("extends, message", [
    ("variant", r"extends makes a circle \(variant -> variant\)"),
    ("loop", r"extends makes a circle \(variant -> loop -> variant\)"),
    ("missing", r"extends: missing names no file .*missing.yaml \(profiles there: loop\)"),
    ("paper.yaml", "must name a profile beside it"),
    (3, "must name a profile beside it"),
])
def test_a_wrong_extends_is_named(tmp_path, extends, message):
    (tmp_path / "loop.yaml").write_text("extends: variant\n")
    (tmp_path / "variant.yaml").write_text(yaml.safe_dump({"extends": extends}))
    with pytest.raises(AllogridError, match=message):
        params.load([ROOT / "params.yaml", tmp_path / "variant.yaml"])


def test_merge_replaces_leaves_and_merges_mappings():
    base = {"a": {"b": 1, "c": [1, 2], "d": {"e": 0}}, "f": 2}
    merged = params.merge(base, {"a": {"c": [3], "d": {"g": 1}}, "f": None})
    assert merged == {"a": {"b": 1, "c": [3], "d": {"e": 0, "g": 1}}, "f": None}
    assert base["a"]["c"] == [1, 2]  # the base is left as it was


def test_a_misspelt_profile_key_is_named(tmp_path):
    overlay = tmp_path / "typo.yaml"
    overlay.write_text("grids:\n  resolutoin_m: 0.2\n")
    with pytest.raises(AllogridError, match=r"(?s)params.yaml \+ .*typo.yaml.*resolutoin_m"):
        params.load([ROOT / "params.yaml", overlay])


def test_allo_ahead_must_be_the_rest_of_the_view(tmp_path):
    overlay = tmp_path / "ahead.yaml"
    overlay.write_text("grids:\n  allo_ahead_m: 45.0\n")
    with pytest.raises(AllogridError, match="grids.allo_ahead_m must be grids.size_m - grids.allo_behind_m"):
        params.load([ROOT / "params.yaml", overlay])


def test_unknown_key_is_named():
    p = default()
    p["grids"]["resolutoin_m"] = 0.2
    with pytest.raises(AllogridError, match="grids.*resolutoin_m"):
        params.validate(p)


def test_wrong_type_is_named():
    p = copy.deepcopy(default())
    p["train"]["epochs"] = "many"
    with pytest.raises(AllogridError, match="train.epochs"):
        params.validate(p)


def test_the_head_is_one_block_for_every_network():
    p = default()
    p["models"]["head"]["residual_base"] = "extrapolation"
    params.validate(p)
    for bad in ({"allo": "extrapolation", "ego": "fed"}, "filter"):
        p["models"]["head"]["residual_base"] = bad
        with pytest.raises(AllogridError, match="models.head.residual_base"):
            params.validate(p)


@pytest.mark.parametrize("key", ["input_base", "input_velocity", "static_weight", "one_step_frac", "residual_base",
                                 "hold_static", "base_spread_px"])
def test_a_removed_or_per_network_head_key_is_named(key):
    """Dropped options and the per-network head keys are refused by name, not ignored."""
    p = default()
    p["models"]["predrnn"][key] = True
    with pytest.raises(AllogridError, match=f"models.predrnn.*{key}"):
        params.validate(p)


@pytest.mark.parametrize("path", [("grids", "filter", "survival"), ("grids", "seed"), ("sequence", "window_stride")],
                         ids=".".join)
def test_missing_key_is_named(path):
    """The grid filter's dataclasses have no defaults: the schema must catch a missing key
    (with its name) before the code would fail on it."""
    p = default()
    node = p
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    with pytest.raises(AllogridError, match=path[-1]):
        params.validate(p)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(AllogridError, match="not found"):
        params.load(tmp_path / "nope.yaml")


def test_schema_symlink_for_snakemake_is_the_package_schema():
    assert (ROOT / "workflow/schemas/params.schema.yaml").resolve() == (
        ROOT / "src/allogrid/params.schema.yaml"
    ).resolve()


def _dotted_keys(node, prefix=""):
    if not isinstance(node, dict):
        return {prefix}
    keys = set()
    for k, v in node.items():
        keys |= _dotted_keys(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}"}
    return keys


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.stem)
def test_profiles_name_only_default_keys_they_change(profile):
    """A profile is an overlay: every key it names exists in params.yaml (a misspelt or
    removed key would otherwise be a silent no-op or an addition), and none repeats its
    default (a repeated default would hide a later change of params.yaml)."""
    from allogrid.workflow import lookup

    ours = _dotted_keys(_own_keys(profile))
    defaults = _base_of(profile)  # for a profile that extends another: what it is merged over
    unknown = sorted(ours - _dotted_keys(default()))
    # a value given per frame kind ({allo: ..., ego: ...}) is one value: the profile may
    # spell it where the default is one flag
    unknown = [k for k in unknown if k.rsplit(".", 1)[-1] not in ("allo", "ego")]
    assert not unknown, f"{profile.name} names keys params.yaml does not have: {unknown}"
    overlay = _own_keys(profile)
    same = sorted(k for k in ours if k.rsplit(".", 1)[-1] not in ("allo", "ego")
                  and lookup(overlay, k) == lookup(defaults, k))
    assert not same, f"{profile.name} repeats values of what it is merged over: {same}"


def test_paper_smoke_differs_from_paper_only_in_counts():
    """params/paper-smoke.yaml is the paper profile with fewer scenes, windows, epochs and
    training windows, on synthetic data (its header says why each key may differ)."""
    from allogrid.workflow import leaf_keys, lookup

    paper = params.load([ROOT / "params.yaml", ROOT / "params/paper.yaml"])
    smoke = params.load([ROOT / "params.yaml", ROOT / "params/paper-smoke.yaml"])
    allowed = {"dataset.source", "dataset.version", "dataset.root", "dataset.test_version",
               "synth.scenes_train", "synth.scenes_test", "synth.duration_s", "sequence.per_scene",
               "train.epochs", "train.max_train_sequences", "report.profile"}
    assert leaf_keys(smoke) == leaf_keys(paper)
    differ = {k for k in leaf_keys(paper) if lookup(paper, k) != lookup(smoke, k)}
    assert differ - allowed == set()
    assert smoke["dataset"]["source"] == "synth"
    # it stacks on paper.yaml rather than repeating it: a change of the paper profile is one edit
    assert yaml.safe_load((ROOT / "params/paper-smoke.yaml").read_text())[params.EXTENDS] == "paper"
    assert _dotted_keys(_own_keys(ROOT / "params/paper-smoke.yaml")) <= allowed


def test_allogrid_profile_writes_a_profile_that_extends_another_resolved(tmp_path):
    from allogrid.cli import main

    out = tmp_path / "params.yaml"
    assert main(["profile", "paper-smoke", "--params", str(ROOT / "params.yaml"),
                 "--profiles", str(ROOT / "params"), "--out", str(out)]) == 0
    written = yaml.safe_load(out.read_text())
    assert params.EXTENDS not in written
    assert written == params.load([ROOT / "params.yaml", ROOT / "params" / "paper-smoke.yaml"])
    assert written["grids"]["resolution_m"] == 0.1  # paper's, through extends
