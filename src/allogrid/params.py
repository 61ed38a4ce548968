"""Loading and validating ``params.yaml``, the one source of every parameter.

Snakemake (``configfile:``) and DVC (``params:``) read the same file; the command line reads
it again here and validates it against ``params.schema.yaml`` so a wrong key or type fails
at start-up with its dotted name, before any work is done.
"""

from __future__ import annotations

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


def load(path: str | Path = "params.yaml") -> dict[str, Any]:
    """Read and validate a params file."""
    path = Path(path)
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
    return validate(params, source=str(path))


def model_epochs(params: dict[str, Any], net: str) -> int:
    """Epochs of ``net``'s training: ``models.<net>.epochs``, or ``train.epochs`` where that is null."""
    return params["models"].get(net, {}).get("epochs") or params["train"]["epochs"]
