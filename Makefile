# Two entry points, each creating its own virtualenv on first use.
#   make demo   set up and fly the demo (main job): installs flightcore only
#   make test   set up and run the test suite (what CI runs): adds the test extras
#   make check  the fast loop while editing: ruff + the unit tests not marked slow (< 60 s)
PYTHON ?= python3
# Test processes (pytest-xdist). Integration tests wait on real-time flights as much as they
# compute, so more workers than cores shortens the run; measured on 2 cores in the README.
JOBS   ?= 4
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test check typecheck paper bench lint clean

$(BIN)/.base: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $@

$(BIN)/.test: $(BIN)/.base
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@

demo: $(BIN)/.base
	$(BIN)/flightcore demo

paper: $(BIN)/.base
	$(BIN)/flightcore paper --out out/paper

test: $(BIN)/.test
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n $(JOBS) --dist worksteal

check: $(BIN)/.test
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -p no:cacheprovider -n 2 -m "not slow" tests/unit

typecheck: $(BIN)/.test
	$(BIN)/mypy

bench: $(BIN)/.test
	$(BIN)/python -m bench

lint: $(BIN)/.test
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) out build *.egg-info
