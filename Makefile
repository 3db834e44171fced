# Two commands set everything up: `make serve` and `make test` (see README.md).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test lint openapi constraints bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

serve: $(STAMP)
	$(BIN)/python -m service

test: $(STAMP)
	@# Browser tests need Debian's chromium; install it where we may (root with apt-get, as
	@# in CI). Elsewhere they skip and say why. Never `playwright install` (it downloads).
	-@command -v chromium >/dev/null || ! command -v apt-get >/dev/null || [ "$$(id -u)" != 0 ] \
		|| (apt-get update -qq && apt-get install -y -qq chromium) \
		|| echo "chromium could not be installed: the browser tests will skip"
	@# The scale-out tests start a real PostgreSQL from Debian's package; same policy.
	-@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || ! command -v apt-get >/dev/null \
		|| [ "$$(id -u)" != 0 ] || (apt-get update -qq && apt-get install -y -qq postgresql) \
		|| echo "postgresql could not be installed: the scale-out tests will skip"
	$(BIN)/ruff check fixture_core service tests bench
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check fixture_core service tests bench

openapi: $(STAMP)
	$(BIN)/python -m service.openapi_export openapi/openapi.json

# The Dockerfile's lock file: the runtime dependencies as a clean install resolves them today.
constraints:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --upgrade pip && .venv-lock/bin/python -m pip install -q .
	{ echo "# The Dockerfile's lock file: every runtime dependency of a clean 'pip install .' on Python 3.11"; \
	  echo "# (pip freeze). Regenerate with 'make constraints'; tests/test_service_image.py checks it."; \
	  .venv-lock/bin/python -m pip freeze --exclude fixture-service; } > constraints.txt
	rm -rf .venv-lock

bench: $(STAMP)
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/icr_anywhere.py
	$(BIN)/python bench/bench_service.py
	$(BIN)/python bench/bench_poll_cost.py
	$(BIN)/python bench/bench_scale.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
