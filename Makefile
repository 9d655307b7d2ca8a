# The two commands of the README:
#   make run   set everything up, build the FMUs, train a short pom-sddpg run on the default
#              scenario, score the shipped trained policy against the IDM and stop baselines,
#              then let it drive over the three Zenoh processes (pomsrl demo)
#   make test  set everything up, build the FMUs, lint and type-check, run the test suite and
#              every benchmark at a small size (bench-quick), then build the wheel and
#              smoke-test it in a fresh venv outside the checkout
# Both are idempotent: a second call only re-runs what changed.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= runs/demo
# mypy cannot follow setuptools' package-dir mapping (pomsrl.cosim lives in cosim/), so it
# reads the package through a tree of links that has the installed layout.
TYPECHECK := build/typecheck

.PHONY: run test setup fmus lint typecheck pytest wheel-smoke bench bench-quick clean

run: setup
	rm -rf $(OUT)
	$(BIN)/pomsrl train --config quickstart --out $(OUT)/train
	$(BIN)/pomsrl evaluate pom-sddpg --baseline idm --baseline stop --out $(OUT)/evaluate
	$(BIN)/pomsrl demo --agent pom-sddpg --out $(OUT)/zenoh

test: setup lint pytest bench-quick wheel-smoke

# The CPU-bound tests in one worker per core, then the timing-dependent ones alone (tests/timing_dependent.py).
pytest: setup
	$(BIN)/python -m pytest -q --durations=15 -n auto -m "not serial"
	$(BIN)/python -m pytest -q --durations=15 -m serial

setup: $(STAMP) fmus

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

fmus: $(STAMP)
	$(BIN)/pomsrl fmus build

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(MAKE) --no-print-directory typecheck

# mypy alone (the last step of lint; also the pre-commit hook).
typecheck: $(STAMP)
	rm -rf $(TYPECHECK) && mkdir -p $(TYPECHECK)/pomsrl
	for entry in pomsrl/*; do ln -s "$(CURDIR)/$$entry" $(TYPECHECK)/pomsrl/; done
	for package in fmus cosim monitor agents tasks integrations carfollowing; do ln -s "$(CURDIR)/$$package" $(TYPECHECK)/pomsrl/$$package; done
	cd $(TYPECHECK) && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p pomsrl

# The wheel, installed with its dependencies in a fresh venv outside the checkout, builds the
# FMUs, simulates and trains from another folder with a fresh cache (tests/wheel_smoke.sh).
wheel-smoke: $(STAMP)
	SMOKE_PYTHON=$(abspath $(BIN))/python bash tests/wheel_smoke.sh

# Every benchmark, full size (tables on stdout, JSON in benchmarks/results/; the learning one
# alone takes about half an hour).
bench: setup
	$(BIN)/python -m benchmarks

# The same benchmarks and code at small sizes, about a minute on 2 cores: a check that each still
# runs, not a measurement (benchmarks/results/*-quick.json).
bench-quick: setup
	$(BIN)/python -m benchmarks --quick --jobs 2

clean:
	rm -rf build runs
