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
    params.load(profile)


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


def test_missing_file_is_named(tmp_path):
    with pytest.raises(AllogridError, match="not found"):
        params.load(tmp_path / "nope.yaml")


def test_schema_symlink_for_snakemake_is_the_package_schema():
    assert (ROOT / "workflow/schemas/params.schema.yaml").resolve() == (
        ROOT / "src/allogrid/params.schema.yaml"
    ).resolve()
