# Set-up and main entry points. `make test` and `make bench` create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test test-acceptance bench example lint venv clean

venv: $(STAMP)

# torch==2.13.0 first: on these machines that exact pin resolves to a local CPU build; an
# unpinned torch would pull a multi-GB CUDA build. pyproject keeps a range (torch>=2.2).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,rl]'
	touch $(STAMP)

# One pytest worker per core (pytest-xdist), a test file per worker at a time so that a
# module's fixtures are built once: on the 2-core CI machine this halves the wall time.
test: $(STAMP)
	$(BIN)/python -m pytest -q -rs -n auto --dist loadfile -m "not acceptance"

# The end-to-end acceptance checks that take up to a minute each (the README walk-through,
# Ctrl-C at 20 moments of bench, bench and a sweep on local Ray): CI runs them after make test.
test-acceptance: $(STAMP)
	$(BIN)/python -m pytest -q -rs -n auto --dist load -m acceptance

# The main job on its built-in default: the closed-loop docking benchmark (expert, oracle,
# mpc-learned with the shipped model, mpc-handcrafted) on the first 10 test-split scenarios of
# each harbour family: the paper's harbour, then the varied family (new harbours, clutter,
# moving starts). Prints both tables; writes the reports, figures and JSON to out/bench and
# out/bench-varied.
bench: $(STAMP)
	$(BIN)/asvdock bench --out out/bench --json out/bench/summary.json
	$(BIN)/asvdock bench --family varied --out out/bench-varied --json out/bench-varied/summary.json

# The behaviour-cloning example (examples/behaviour_cloning.py): small dataset, BC policy,
# evaluation in the Gymnasium env, and a 3-scenario benchmark beside mpc-learned (about 2 min).
example: $(STAMP)
	$(BIN)/python -m examples.behaviour_cloning

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) build *.egg-info
