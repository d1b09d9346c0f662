# Everything a fresh machine needs: `make demo`, `make test`. Each sets itself up first.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_OUT ?= out/demo

.PHONY: setup test lint demo bench schemas compose-test clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,view]'
	touch $(STAMP)

setup: $(STAMP)

test: setup
	$(PY) -m pytest

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	# Each service's entry point on its own: they are scripts, all named main.py.
	for main in services/*/main.py; do $(VENV)/bin/mypy "$$main" || exit 1; done

schemas: setup
	$(VENV)/bin/hitchview schemas

# The whole stack (router and every service as processes) on the simulated vehicle for 30 s, recorded.
demo: setup
	rm -f $(DEMO_OUT)/drive.mcap
	$(VENV)/bin/hitchview up --duration 30 --out $(DEMO_OUT) --record $(DEMO_OUT)/drive.mcap

# A real `docker compose up` of compose.yaml, checked over 127.0.0.1 (installs Docker if needed).
compose-test: setup
	deploy/docker/compose-test.sh

bench: setup
	$(VENV)/bin/hitchview bench bev

clean:
	rm -rf $(VENV) out build .pytest_cache .ruff_cache
