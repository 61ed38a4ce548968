#!/usr/bin/env bash
# Snakemake runs this inside the new conda environment once it is created (its name is the
# environment file's with .post-deploy.sh), from its working directory: the project root,
# where every rule's paths and params.yaml are read too. As `make env` does: the lock
# without resolution (lpips would otherwise pull in torchvision, which breaks a CPU build of
# torch; docs/architecture.md), then the package itself, editable, so that the jobs run the
# checkout's code.
set -euo pipefail
if [ ! -f requirements/lock.txt ] || ! grep -q '^name = "allogrid"' pyproject.toml 2>/dev/null; then
    echo "allogrid.post-deploy.sh: run snakemake from the allogrid project root (found no requirements/lock.txt and pyproject.toml in $PWD)" >&2
    exit 1
fi
python -m pip install --quiet --no-deps -r requirements/lock.txt
python -m pip install --quiet --no-deps --no-build-isolation -e .
python -c "import importlib.util as u, torch, nuscenes, allogrid; assert u.find_spec('lpips'), 'lpips missing'"
