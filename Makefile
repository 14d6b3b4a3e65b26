# IraqiUNav — two commands do everything on a fresh machine:
#   make reproduce   (virtual environment from environment.lock, then every notebook via papermill)
#   make test        (same environment, then the test suite)
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
PROFILE ?= quick

.PHONY: venv reproduce test lint bench lock clean-cache

$(VENV)/.installed: environment.lock pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r environment.lock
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

# Regenerate the lock from the current environment (see README, "The environment lock").
lock: venv
	$(BIN)/pip freeze --all --exclude-editable | grep -v -E '^(pip|unav-core)==' > environment.lock

clean-cache:
	rm -rf data/cache runs
