# IraqiUNav — two commands do everything on a fresh machine:
#   make reproduce   (virtual environment from environment.lock, then every notebook via papermill)
#   make test        (same environment, then the test suite)
# The one prerequisite is a Python 3.11 interpreter: `python3.11` on PATH or `make PYTHON=/path/to/python3.11`.
PYTHON  ?= python3.11
VENV    ?= .venv
BIN     := $(VENV)/bin
PROFILE ?= quick
KERNEL  := iraqiunav

# Expanded only when the venv is created, so targets that do not need a new venv run without it.
PYTHON_VERSION = $(shell $(PYTHON) -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)
PYTHON_CHECK = $(if $(PYTHON_VERSION),$(if $(filter 3.11,$(PYTHON_VERSION)),,$(error $(PYTHON) is Python \
	$(PYTHON_VERSION); IraqiUNav needs Python 3.11: install it or run make PYTHON=/path/to/python3.11)),$(error \
	$(PYTHON) not found; IraqiUNav needs Python 3.11: install it or run make PYTHON=/path/to/python3.11))

.PHONY: venv reproduce test lint bench lock lab clean-cache

$(VENV)/.installed: environment.lock pyproject.toml
	$(if $(wildcard $(BIN)/python),@true,$(PYTHON_CHECK)$(PYTHON) -m venv $(VENV))
	$(BIN)/pip install --quiet --disable-pip-version-check --require-hashes -r environment.lock
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

venv: $(VENV)/.installed

reproduce: venv
	$(BIN)/unav reproduce --profile $(PROFILE)

test: venv
	$(BIN)/python -m pytest -q

lint: venv
	$(BIN)/ruff check unav_core tests benchmarks

bench: venv
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

# Recompile environment.lock (hash-pinned) from requirements.in; versions already locked are kept
# unless requirements.in asks otherwise (see README, "The environment lock").
lock: venv
	CUSTOM_COMPILE_COMMAND="make lock" $(BIN)/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras \
		--no-emit-index-url --no-emit-find-links --output-file environment.lock requirements.in

# JupyterLab on the project's venv, kernel "iraqiunav", opened on notebooks/ (--allow-root when run as root).
lab: venv
	$(BIN)/python -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "IraqiUNav (Python 3.11)"
	$(BIN)/jupyter lab --notebook-dir=notebooks --MappingKernelManager.default_kernel_name=$(KERNEL) \
		$(if $(filter 0,$(shell id -u)),--allow-root) $(LAB_ARGS)

clean-cache:
	rm -rf data/cache runs
