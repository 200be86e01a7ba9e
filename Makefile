# The newcomer's two commands (see README.md). Both create .venv and install deep-irl into it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test install bench

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install -q -e ".[dev]"

# The default experiment, end to end.
demo: install
	$(BIN)/deep-irl-train

# The test suite (what CI runs), one worker per core; the two tests that use the installed wheel
# share one worker (--dist loadgroup), which builds it once.
test: install
	$(BIN)/python -m pytest -n auto --dist loadgroup

# The planner benchmark (minutes; see docs/planner.md).
bench: install
	$(BIN)/python scripts/bench_planner.py --json docs/results/bench_planner.json
