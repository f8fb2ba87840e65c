# Two commands for a newcomer: `make demo` and `make test`. Everything installs from here.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
PYTEST  := $(BIN)/python -m pytest

.PHONY: setup lint test test-all test-realtime demo bench results soak clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c requirements.lock -e '.[dev]'
	touch $(STAMP)

# ruff (rule set justified in pyproject.toml), mypy on models/ and the link layer, the import contracts
lint: setup
	$(BIN)/ruff check models hil vps_emulator tests bench
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

test: setup
	$(PYTEST) -m "not slow and not realtime and not pythonfmu_inprocess" -q --doctest-modules models hil vps_emulator tests

# verdicts that depend on wall-clock timing (real-time pacing on this machine)
test-realtime: setup
	$(PYTEST) -m realtime -q tests

test-all: setup
	$(PYTEST) -q --doctest-modules models hil vps_emulator tests

demo: setup
	$(BIN)/hil demo

bench: setup
	$(BIN)/python bench/run_all.py

# every figure README.md and docs/ quote: the scripts behind them (offline first, real time
# last; run it on a quiet machine and a clean tree), then the tables between their markers
results: setup
	$(BIN)/python bench/run_all.py --results

soak: setup
	$(BIN)/python bench/soak.py

clean:
	rm -rf $(VENV) results .pytest_cache .mypy_cache .ruff_cache
