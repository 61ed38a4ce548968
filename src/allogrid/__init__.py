"""allogrid: allo-centric vs ego-centric dynamic occupancy grid prediction, reproducibly."""

from importlib import metadata

try:
    # one home for the version: pyproject.toml, as the installed package's metadata holds it
    __version__ = metadata.version("allogrid")
except metadata.PackageNotFoundError:  # the sources on sys.path without an install
    __version__ = "unknown (not installed: pip install -e .)"
