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


@pytest.mark.parametrize("profile", sorted((ROOT / "profiles").glob("*.yaml")), ids=lambda p: p.stem)
def test_profiles_are_valid(profile):
    # read with libyaml's parser: the same values as PyYAML's pure-Python safe_load
    assert params.load(profile) == yaml.safe_load(profile.read_text())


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


@pytest.mark.parametrize("profile", sorted((ROOT / "profiles").glob("*.yaml")), ids=lambda p: p.stem)
def test_profiles_have_the_default_keys(profile):
    """A key added to params.yaml must be added to every profile too (no silent defaults)."""
    ours = _dotted_keys(yaml.safe_load(profile.read_text()))
    expected = _dotted_keys(default())
    assert ours == expected, f"{profile.name}: missing {sorted(expected - ours)}, extra {sorted(ours - expected)}"


def test_paper_smoke_differs_from_paper_only_in_counts():
    """profiles/paper-smoke.yaml is the paper profile with fewer scenes, windows, epochs and
    training windows, on synthetic data (its header says why each key may differ)."""
    from allogrid.workflow import leaf_keys, lookup

    paper = yaml.safe_load((ROOT / "profiles/paper.yaml").read_text())
    smoke = yaml.safe_load((ROOT / "profiles/paper-smoke.yaml").read_text())
    allowed = {"dataset.source", "dataset.version", "dataset.root", "dataset.test_version",
               "synth.scenes_train", "synth.scenes_test", "synth.duration_s", "sequence.per_scene",
               "train.epochs", "train.max_train_sequences", "report.profile"}
    assert leaf_keys(smoke) == leaf_keys(paper)
    differ = {k for k in leaf_keys(paper) if lookup(paper, k) != lookup(smoke, k)}
    assert differ - allowed == set()
    assert smoke["dataset"]["source"] == "synth"
