# The two commands a new user runs: `make reproduce` (the whole study) and `make test`.
# Both build the same pinned environment in .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
CORES  ?= 2
PROFILE ?=

.PHONY: reproduce test lint env scenes dvc-repro readme readme-figures gpu-wheels

env: $(STAMP)

# torch goes first and with its dependencies (a CUDA build pulls its nvidia-* wheels); the
# rest comes from the lock without resolution, which keeps lpips from dragging in
# torchvision (it breaks the torch build, docs/architecture.md). pip byte-compiles what it
# installs one file at a time; compiling the whole environment afterwards on every core is
# the same bytecode for less of the install's time (116 s against 88 s on 2 cores,
# docs/performance.md), and the environments of CI and of this image do not write it lazily
# (PYTHONDONTWRITEBYTECODE), so without it every job would recompile torch on import. As
# pip does, a source that does not compile under this interpreter (a test helper in newer
# syntax) is skipped: the result of compile_dir is not the build's.
# The last step compiles the CPU grid filter's numba kernels into their on-disk cache
# (docs/grids.md, "Compile cost"), so that neither the first grid job nor each test worker
# pays the compile.
$(STAMP): requirements/lock.txt pyproject.toml
	@$(PYTHON) -c "import sys; sys.exit(0 if sys.version_info >= (3, 11, 4) else 'allogrid needs Python >= 3.11.4 (tarfile extraction filters); $(PYTHON) is ' + sys.version.split()[0] + ': run make PYTHON=python3.12 (or another >= 3.11.4)')"
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip "setuptools>=77"
	$(BIN)/pip install --quiet --no-compile torch==2.13.0
	$(BIN)/pip install --quiet --no-compile --no-deps -r requirements/lock.txt
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -c "import compileall as c, sysconfig as s; c.compile_dir(s.get_paths()['purelib'], quiet=2, workers=0)"
	$(BIN)/python -c "import importlib.util as u, torch, nuscenes, snakemake, dvc, allogrid; assert u.find_spec('lpips'), 'lpips missing'"
	$(BIN)/python -c "from allogrid.grids.compile_cache import warm_cache; print(f'numba kernels compiled into their cache in {warm_cache():.0f} s')"
	touch $(STAMP)

# `make reproduce PROFILE=paper` writes params.yaml as its defaults with params/paper.yaml's
# keys over them (both Snakemake and DVC read params.yaml; `git checkout params.yaml` brings
# the defaults back), then runs the study: `snakemake --cores N` through `allogrid
# reproduce`, so that after an interruption the same command continues.
reproduce: $(STAMP)
ifneq ($(PROFILE),)
	$(BIN)/allogrid profile $(PROFILE)
endif
	PATH=$(CURDIR)/$(BIN):$$PATH $(BIN)/allogrid reproduce --cores $(CORES)

# DVC's per-scene stages iterate over workflow/scenes.yaml, and its report reads the set of
# networks there, its trainings and input sizes too. Nothing needs this target: the
# Snakefile rewrites the file as it parses, and DVC's `scenes` stage does when params.yaml
# changed it (docs/running.md); it writes the file by hand.
scenes: $(STAMP)
	$(BIN)/allogrid scenes --write workflow/scenes.yaml

# `dvc repro` with the environment's commands on the PATH; each stage it runs records its
# job for Snakemake as it ends (allogrid.workflow.record_in_snakemake).
dvc-repro: $(STAMP)
	PATH=$(CURDIR)/$(BIN):$$PATH $(BIN)/dvc repro

# Four pytest-xdist workers on the 2-core machine, each test file whole on one of them (a
# file's tests share a project copy), in the order of tests/conftest.py's FILE_ORDER: the
# end-to-end, kill and SLURM runs start together (the SLURM test mostly waits on the
# executor's status checks), the files that copy the end-to-end run follow, and the
# longest short files go first so that none is left alone at the end. More workers only
# slowed every job by contention (docs/performance.md). TEST_WORKERS=0 runs in one process.
TEST_WORKERS ?= 4
test: $(STAMP)
	PATH=$(CURDIR)/$(BIN):$$PATH ALLOGRID_NO_PROGRESS=1 $(BIN)/python -m pytest $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder) $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/snakefmt --check Snakefile workflow/rules
	$(BIN)/snakemake --lint

# The README's results section (Table I and the generated findings), the results page's
# metrics per horizon and their figures, from the last default run's results/; the run is
# named by its commit (commit first: a run of a dirty tree is refused).
readme: readme-figures
	$(BIN)/allogrid readme --table results/table.md --readme README.md --horizons results/plots/horizons.md --results-page docs/results.md

# The figures README.md and docs/results.md show, copied from the last default run's results/
# (the animation: the ego grid's test window where the ego turns most, truth beside every model).
readme-figures:
	mkdir -p docs/figures
	cp results/plots/fig3.png results/figures/fig4_allo_0.png results/figures/anim_ego_0.gif docs/figures/
	cp $$(ls results/grids/fig2_*.png | head -1) docs/figures/fig2.png

# The packages benchmarks/gpu_check.sh needs beyond a CUDA image's PyTorch, NumPy and PyYAML
# (the params schema's validator), as Python 3.12 x86-64 wheels for a machine without
# internet; versions from the lock.
GPU_WHEELS := $(shell grep -iE '^(jsonschema|jsonschema-specifications|referencing|rpds-py)==' requirements/lock.txt)
gpu-wheels: $(STAMP)
	$(BIN)/pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
	  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
	  -d .whl $(GPU_WHEELS)
