# For `snakemake --sdm conda` (a cluster whose nodes lack the project's .venv): the pinned
# environment that `make env` builds. conda hands the pip list below to pip as a
# requirements file, which takes no --no-deps and resolves relative paths from wherever
# Snakemake put its copy of this file, so the list is torch alone; the rest, the lock
# without resolution and the package itself, is allogrid.post-deploy.sh's work.
# Snakemake names an environment by the hash of this file and its post-deploy script only:
# the lock's digest below makes a change of the lock a new environment
# (tests/test_conda_env.py checks it is the lock's).
# requirements/lock.txt sha256: 831f72f6301f6cc7b2268482b7a39b3619967dfe26b0ee99a5b1bbddda82b526
channels:
  - conda-forge
dependencies:
  - python>=3.11.4,<3.12  # tarfile.data_filter, as pyproject.toml requires
  - pip
  - setuptools>=77  # the post-deploy script builds the checkout without isolation, as pyproject.toml's build-system requires
  - pip:
      - torch==2.13.0
