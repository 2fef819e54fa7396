# make run   - the main job on the default paper scenario
# make test  - the test suite
# Both create .venv with the pinned dependencies first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENARIO ?= config/step.yaml

.PHONY: run test paper docs clean

$(VENV): requirements.txt requirements-dev.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(VENV)

run: $(VENV)
	$(BIN)/blfanbg simulate $(SCENARIO) --duration 5.0

test: $(VENV)
	$(BIN)/python -m pytest -q test

paper: $(VENV)
	$(BIN)/blfanbg paper --out paper_out

docs: $(VENV)
	$(BIN)/blfanbg docs --out docs/parameters.md

clean:
	rm -rf $(VENV) build install log paper_out .pytest_cache
