"""Loading and validating ``params.yaml``, the one source of every parameter.

Snakemake (``configfile:``) and DVC (``params:``) read the same file; the command line reads
it again here and validates it against ``params.schema.yaml`` so a wrong key or type fails
at start-up with its dotted name, before any work is done.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from allogrid.errors import AllogridError
from allogrid.values import is_finite, is_integer

SCHEMA_RESOURCE = "params.schema.yaml"


# libyaml's parser under PyYAML's safe constructors: the same values as yaml.safe_load, about
# seven times faster on params.yaml and the schema, which every allogrid command reads
# (26 against 182 ms, benchmarks/bench_startup.py)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml(text: str) -> Any:
    return yaml.load(text, Loader=_LOADER)


def load_schema() -> dict[str, Any]:
    text = resources.files("allogrid").joinpath(SCHEMA_RESOURCE).read_text()
    return _yaml(text)


def _dotted(path) -> str:
    return ".".join(str(p) for p in path) or "<top level>"


def validate(params: dict[str, Any], source: str = "params") -> dict[str, Any]:
    """Raise AllogridError naming the first offending key; return ``params`` unchanged."""
    import jsonschema

    # JSON Schema counts 25.0 as an integer, but a YAML `25.0` reaches Python as a float,
    # which then fails deep inside (a slice, a range) with a traceback: only real integers
    base = jsonschema.Draft202012Validator
    # and a number is finite: YAML's .nan and .inf are floats that every bound lets through
    strict = base.TYPE_CHECKER.redefine_many({
        "integer": lambda _checker, value: is_integer(value),
        "number": lambda _checker, value: is_finite(value),
    })
    validator = jsonschema.validators.extend(base, type_checker=strict)(load_schema())
    errors = sorted(validator.iter_errors(params), key=lambda e: list(e.absolute_path))
    if errors:
        lines = []
        for err in errors[:10]:
            where = _dotted(err.absolute_path)
            lines.append(f"  {where}: {err.message}")
        raise AllogridError(f"invalid parameters in {source}:\n" + "\n".join(lines))
    return params


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise AllogridError(f"params file not found: {path} (expected a YAML file like params.yaml)")
    try:
        params = _yaml(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise AllogridError(f"params file {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                            "expected a YAML file like params.yaml") from exc
    except OSError as exc:
        raise AllogridError(f"params file {path} cannot be read ({exc.strerror or exc})") from exc
    except yaml.YAMLError as exc:
        # the parser read a string, so its marks name "<unicode string>": name the file instead
        raise AllogridError(f"params file {path} is not valid YAML: {str(exc).replace('<unicode string>', str(path))}") from exc
    if not isinstance(params, dict):
        raise AllogridError(f"params file {path} must hold a mapping of sections, got {type(params).__name__}")
    return params


# A profile's top-level ``extends: NAME``: it is params/NAME.yaml (the file beside it) with
# its own keys over it, so that a variant repeats none of its base's keys.
EXTENDS = "extends"


def _with_bases(path: Path, within: tuple[Path, ...] = ()) -> list[dict[str, Any]]:
    """The params file ``path`` preceded by the profiles it extends, base first; each one
    without its ``extends`` key."""
    params = _read(path)
    if EXTENDS not in params:
        return [params]
    name = params.pop(EXTENDS)
    if not isinstance(name, str) or not name or "/" in name or name.endswith(".yaml"):
        raise AllogridError(f"params file {path}: {EXTENDS} must name a profile beside it (a file name without "
                            f".yaml, e.g. {EXTENDS}: paper), got {name!r}")
    base = path.parent / f"{name}.yaml"
    chain = (*within, path.resolve())
    if base.resolve() in chain:
        names = " -> ".join(p.stem for p in (*chain, base.resolve()))
        raise AllogridError(f"params file {path}: {EXTENDS} makes a circle ({names})")
    if not base.is_file():
        found = sorted(p.stem for p in path.parent.glob("*.yaml") if p.resolve() != path.resolve())
        raise AllogridError(f"params file {path}: {EXTENDS}: {name} names no file {base} "
                            f"(profiles there: {', '.join(found) or 'none'})")
    return [*_with_bases(base, chain), params]


def merge(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay`` over it: mappings merge key by key, any other value (a list,
    a number, a string, null) replaces the base's whole. Snakemake's ``--configfile`` merges
    the same way, so a profile means the same to it and to the commands."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def check_consistent(params: dict[str, Any], source: str) -> None:
    """Values that must agree with each other (the schema checks each alone)."""
    ds = params["dataset"]
    split, locations = ds.get("split", "official"), ds.get("test_locations") or []
    if split == "location" and ds["source"] != "nuscenes":
        raise AllogridError(f"invalid parameters in {source}: dataset.split 'location' needs dataset.source nuscenes "
                            f"(got {ds['source']!r}; a synthetic run's split is synth.scenes_train / scenes_test)")
    if split == "location" and not locations:
        raise AllogridError(f"invalid parameters in {source}: dataset.split is 'location' but dataset.test_locations "
                            "is empty: name the locations whose scenes are tested (nuScenes: boston-seaport, "
                            "singapore-onenorth, singapore-queenstown, singapore-hollandvillage)")
    if split != "location" and locations:
        raise AllogridError(f"invalid parameters in {source}: dataset.test_locations is {locations} but dataset.split "
                            f"is {split!r}: set dataset.split: location, or test_locations: []")
    g = params["grids"]
    if abs(g["allo_behind_m"] + g["allo_ahead_m"] - g["size_m"]) > 1e-6:
        raise AllogridError(
            f"invalid parameters in {source}: grids.allo_ahead_m must be grids.size_m - grids.allo_behind_m "
            f"({g['size_m']} - {g['allo_behind_m']}), got {g['allo_ahead_m']}")


def describe(paths: str | Path | Sequence[str | Path]) -> str:
    """How an error message names one params file or a file with overlays."""
    return str(paths) if isinstance(paths, (str, Path)) else " + ".join(str(p) for p in paths)


class ParamsFiles(str):
    """A command's ``--params``: a params file and the profiles merged over it, in order. As a
    string it is how messages name them (one path alone, as without profiles); ``load``
    reads ``.paths``."""

    def __new__(cls, paths: Sequence[str]):
        self = super().__new__(cls, describe(paths[0] if len(paths) == 1 else paths))
        self.paths = [str(p) for p in paths]
        return self


def params_argv(paths: str | Path | Sequence[str | Path]) -> list[str]:
    """The ``--params`` arguments that hand these files on to another command."""
    paths = getattr(paths, "paths", paths)
    files = [paths] if isinstance(paths, (str, Path)) else paths
    return [arg for path in files for arg in ("--params", str(path))]


def load(paths: str | Path | Sequence[str | Path] = "params.yaml") -> dict[str, Any]:
    """Read and validate a params file, or a params file with overlays (profiles) merged over
    it in order, each after the profile it ``extends``: the merged values are validated, so
    a key a profile misspells is named."""
    # a command's --params (allogrid.cli.ParamsFiles) is a str that carries its files
    paths = getattr(paths, "paths", paths)
    files = [Path(paths)] if isinstance(paths, (str, Path)) else [Path(p) for p in paths]
    params: dict[str, Any] = {}
    for path in files:
        for layer in _with_bases(path):
            params = merge(params, layer)
    source = describe(paths)
    validate(params, source=source)
    check_consistent(params, source)
    return params


def model_epochs(params: dict[str, Any], net: str) -> int:
    """Epochs of ``net``'s training: ``models.<net>.epochs``, or ``train.epochs`` where that is null."""
    return params["models"].get(net, {}).get("epochs") or params["train"]["epochs"]


def input_sizes(params: dict[str, Any]) -> list[int]:
    """Every input size a network block of ``models`` asks for (one array per size is written).

    All blocks, not only ``train.nets``: which networks a run trains, and in what order,
    then changes nothing in the sequences. The sequences stage declares this set
    (``input_sizes``, allogrid.workflow.DERIVED), not each block's key, so that a new network
    of an existing size reruns nothing of the others.
    """
    return sorted({int(block["input_size"]) for block in params["models"].values() if "input_size" in block})
