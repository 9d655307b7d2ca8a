# The two commands of the README:
#   make run   set everything up, build the FMUs, run the default scenario end to end
#   make test  set everything up, build the FMUs, run the test suite
# Both are idempotent: a second call only re-runs what changed.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= runs/demo

.PHONY: run test setup fmus bench clean

run: setup
	$(BIN)/pomsrl simulate scenarios/car_following.toml --out $(OUT)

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
