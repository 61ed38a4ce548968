"""Write params.yaml as the defaults with a profile's keys over them (`make reproduce PROFILE=x`).

A profile (``params/<name>.yaml``) holds only the keys it changes, from the defaults or from
the profile it names in ``extends`` (allogrid.params.EXTENDS). Snakemake merges it
itself (``--configfile``), but DVC reads ``params.yaml`` alone, so selecting a profile for
both tools writes the merged file there, validated. The defaults come back with
``git checkout params.yaml``; merging onto a params.yaml that holds another profile is
refused, since its defaults are gone.
"""

from __future__ import annotations

from pathlib import Path

HEADER = ("# Written by `allogrid profile {name}`: the defaults of params.yaml with params/{name}.yaml\n"
          "# (after any profile it extends) over them. Both Snakemake and DVC read this file;\n"
          "# `git checkout params.yaml` restores the defaults (with their comments).\n")


def add_arguments(parser) -> None:
    parser.add_argument("name", help="the profile: params/<name>.yaml")
    parser.add_argument("--profiles", type=Path, default=Path("params"), help="folder of the profiles (default: %(default)s)")
    parser.add_argument("--out", type=Path, help="where to write the merged parameters (default: the --params file)")


def merged_profile(base: str | Path, profile: Path, name: str) -> dict:
    """The parameters of ``base`` with ``profile`` merged over them, validated; refused where
    ``base`` already holds another profile (``report.profile``)."""
    from allogrid import params as P
    from allogrid.errors import AllogridError

    defaults = P.load(base)
    holds = defaults["report"]["profile"]
    if holds not in ("default", name):
        raise AllogridError(
            f"{base} holds the profile {holds!r}, not the defaults: restore them "
            f"(`git checkout {base}`) before selecting {name!r}")
    if not profile.is_file():
        found = sorted(p.stem for p in profile.parent.glob("*.yaml"))
        raise AllogridError(f"no profile {name!r}: {profile} does not exist (profiles: {', '.join(found) or 'none'})")
    return P.load([base, profile])


def run(args) -> int:
    import yaml

    from allogrid.atomic import write_text_atomic
    from allogrid.writable import check_outputs

    base = args.params.paths[0] if len(args.params.paths) == 1 else args.params
    out = args.out or Path(args.params.paths[0])
    check_outputs(files=[out])
    merged = merged_profile(base, args.profiles / f"{args.name}.yaml", args.name)
    write_text_atomic(out, HEADER.format(name=args.name) + yaml.safe_dump(merged, sort_keys=False))
    return 0
