# make run   - the main job on the default paper scenario
# make test  - the test suite
# Both create .venv with the pinned dependencies first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SCENARIO ?= config/step.yaml
DURATION ?= 2.0

.PHONY: run test test-fast paper docs clean constraints

CHECK_PYTHON = @$(PYTHON) -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if (3, 11) <= v <= (3, 13) else \
	"blfanbg_ros needs Python 3.11-3.13 (the pinned numpy, matplotlib and hypothesis); $(PYTHON) is %d.%d: " \
	"run make PYTHON=python3.11 (or 3.12, 3.13)" % v)'

$(VENV): requirements.txt requirements-dev.txt constraints.txt setup.py
	$(CHECK_PYTHON)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements-dev.txt -c constraints.txt
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(VENV)

# The sim and controller nodes over real DDS (lockstep), then the metrics table of the run.
run: $(VENV)
	$(BIN)/blfanbg bringup $(SCENARIO) --duration $(DURATION)

# Two passes: the tests not marked serial on every core (pytest-xdist), then the serial ones alone (they measure
# wall-clock timing, deadlines or DDS losses, or run two arms at once).  Both always run; either failing fails.
test: $(VENV)
	$(BIN)/python -m pytest -q -rs -n auto --dist loadfile --durations=15 -m "not serial" test; a=$$?; \
	$(BIN)/python -m pytest -q -rs --durations=5 -m serial test; b=$$?; \
	[ $$a -eq 0 ] && [ $$b -eq 0 ]

# the tests that start no ROS process and take seconds
test-fast: $(VENV)
	$(BIN)/python -m pytest -q -n auto --dist load test -m "not ros and not slow"

paper: $(VENV)
	$(BIN)/blfanbg paper --out paper_out

docs: $(VENV)
	$(BIN)/blfanbg docs --out docs/parameters.md

clean:
	rm -rf $(VENV) build install log paper_out .pytest_cache

# Re-pin every transitive dependency after changing requirements*.txt (from a fresh venv).
constraints:
	$(CHECK_PYTHON)
	rm -rf .venv-pin && $(PYTHON) -m venv .venv-pin
	.venv-pin/bin/pip install --quiet --disable-pip-version-check -r requirements-dev.txt || { rm -rf .venv-pin; exit 1; }
	{ head -2 constraints.txt; .venv-pin/bin/pip freeze --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt && rm -rf .venv-pin
