# Set-up on a fresh machine needs only python3 and make:
#   make test   creates .venv if missing, installs the project with its test extras, lints, runs the suite
#   make demo   creates .venv if missing, installs the project, runs `ocsw demo`
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo lint format install bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/ocsw demo

bench: $(STAMP)
	$(BIN)/python benchmarks/accuracy.py
	$(BIN)/python benchmarks/throughput_estimators.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache recordings/*.rrd recordings/*.parquet recordings/*.json recordings/*.csv
