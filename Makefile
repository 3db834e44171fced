# Two commands set everything up: `make serve` and `make test` (see README.md).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test lint openapi bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

serve: $(STAMP)
	$(BIN)/python -m service

test: $(STAMP)
	$(BIN)/ruff check fixture_core service tests bench
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check fixture_core service tests bench

openapi: $(STAMP)
	$(BIN)/python -m service.openapi_export openapi/openapi.json

bench: $(STAMP)
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_service.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
