# The two commands of the README:
#   make run   set everything up, build the FMUs, train a short pom-sddpg run on the default
#              scenario, then drive it over the three Zenoh processes (pomsrl demo)
#   make test  set everything up, build the FMUs, run the test suite
# Both are idempotent: a second call only re-runs what changed.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= runs/demo

.PHONY: run test setup fmus bench clean

run: setup
	rm -rf $(OUT)
	$(BIN)/pomsrl train --config quickstart --out $(OUT)/train
	$(BIN)/pomsrl demo --agent $(OUT)/train --out $(OUT)/zenoh

test: setup
	$(BIN)/python -m pytest -q

setup: $(STAMP) fmus

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

fmus: $(STAMP)
	$(BIN)/pomsrl fmus build

bench: setup
	$(BIN)/python -m benchmarks

clean:
	rm -rf build runs
