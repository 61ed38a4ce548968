# For `snakemake --use-conda` (e.g. on a cluster without the project's .venv): the same
# pinned environment that `make` builds, torch first, the lock without resolution.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - --no-deps
      - -r ../../requirements/lock.txt
      - -e ../..
