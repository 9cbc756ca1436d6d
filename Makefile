# Set-up and main entry points. `make test` and `make bench` create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test bench lint venv clean

venv: $(STAMP)

# torch==2.13.0 first: on these machines that exact pin resolves to a local CPU build; an
# unpinned torch would pull a multi-GB CUDA build. pyproject keeps a range (torch>=2.2).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

# The main job on a built-in default. Until the closed-loop benchmark lands, the closest thing:
# a small expert dataset and a figure of one of its episodes.
bench: $(STAMP)
	$(BIN)/asvdock generate --out out/bench/data --n-train 8 --n-test 2 --workers 2 --json out/bench/manifest.json
	$(BIN)/asvdock plot --data out/bench/data --split test --index 0 --out out/bench/episode.png

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) build *.egg-info
