# Two commands for a newcomer: `make demo` and `make test`. Everything installs from here.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
PYTEST  := $(BIN)/python -m pytest

.PHONY: setup test test-all demo bench soak clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c requirements.lock -e '.[dev]'
	touch $(STAMP)

test: setup
	$(PYTEST) -m "not slow" -q --doctest-modules models hil vps_emulator tests

test-all: setup
	$(PYTEST) -q --doctest-modules models hil vps_emulator tests

demo: setup
	$(BIN)/hil demo

bench: setup
	$(BIN)/python bench/run_all.py

soak: setup
	$(BIN)/python bench/soak.py

clean:
	rm -rf $(VENV) results .pytest_cache
