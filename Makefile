# lander: two commands on a fresh machine with Python 3.11:
#   make book   # build the rendered book from the shipped artifacts (PRESET=smoke for a quick one)
#   make test   # lint, unit tests, smoke-run every notebook, build the book, check it in a browser
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# auto: the paper-length `long` run once every stage of it is current, the shipped `book` run
# until then (lander.book.build.default_book_preset)
PRESET ?= auto
JOBS ?= 2

.PHONY: book book-run long-run test unit lint format bench bench-gpu notebooks smoke-data smoke-book browser-deps verify clean help lab

help:
	@echo "make book [PRESET=auto|book|long|smoke|paper]  execute the notebooks with papermill, build the book"
	@echo "make test                            lint + unit tests + smoke book + browser check"
	@echo "make book-run | long-run             (hours) resume and finish a shipped run"
	@echo "make lab                            JupyterLab on the chapters (each .py opens as a notebook)"
	@echo "make lint | format | bench | bench-gpu | verify | clean"

# The install step: create the venv when missing, (re)install when pyproject.toml changed.
# pip finds the local torch 2.13.0 CPU wheel on the project's machines.
$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python 3.11 is required)"; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev,ray]"
	@touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check lander tests bench notebooks
	$(VENV)/bin/ruff format --check lander tests bench notebooks

format: $(STAMP)
	$(VENV)/bin/ruff format lander tests bench notebooks
	$(VENV)/bin/ruff check --fix lander tests bench notebooks

# The Ray tests start real Ray instances; run them in their own processes after the rest
# (the two-node cluster's teardown is `ray stop --force`: every Ray process of the machine).
# A driver whose raylet dies is ended by Ray with no failure printed: lander.ray_test_runner
# then shows Ray's logs and runs the file once more (a failing test is never rerun).
unit: $(STAMP)
	$(PY) -m pytest --ignore=tests/test_ray.py --ignore=tests/test_ray_cluster.py
	$(PY) -m lander.ray_test_runner tests/test_ray.py
	$(PY) -m lander.ray_test_runner tests/test_ray_cluster.py

# Chromium for the browser check (Debian package); installed only when missing.
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else echo "error: the browser check needs Chromium: sudo apt-get install chromium"; exit 1; fi; }

# Execute every notebook under PRESET with papermill, then build the HTML with warnings as errors.
notebooks: $(STAMP)
	$(PY) -m lander book-notebooks --preset $(PRESET)

book: notebooks
	$(VENV)/bin/jupyter-book build book --warningiserror --keep-going --quiet
	$(PY) -m lander.book.checks offline book/_build/html
	@echo "book built: book/_build/html/index.html (PRESET=$(PRESET); the intro names the preset)"

# Every stage the smoke books read, of smoke and of its longer twin, recomputed from empty
# folders (lander.book.build.SMOKE_STEPS; the unit tests of the report read them too).
# `make book PRESET=smoke` makes the same when any of it is missing or stale.
smoke-data: $(STAMP)
	$(PY) -m lander smoke-data --quiet

# The README's quick book as a fresh clone builds it: no smoke data, `make book PRESET=smoke`.
smoke-book: $(STAMP)
	rm -rf data/smoke data/smoke-long
	$(MAKE) book PRESET=smoke

# A shipped run (hours): resume pretraining from its checkpoints, then every later stage.
# long-run also reruns the book run's gap stage, which reads the long seeds (read only,
# outside its hash) so that chapter 9 of the comparison book holds every one of them, and
# the book run's bellman stage after it; they need only the finished pretraining, so they
# run beside the long run's later stages instead of after them.
book-run long-run: $(STAMP)
	$(PY) -m lander run pretrain --preset $(@:-run=) --resume
	@set -e; $(if $(filter long-run,$@),{ $(PY) -m lander run gap --preset book && $(PY) -m lander run bellman --preset book; } & gap=$$!;) \
	$(PY) -m lander reproduce --preset $(@:-run=); $(if $(filter long-run,$@),wait $$gap)

# Every shipped run (book always, long once every stage of it is current), twice: with this
# machine's own kernels, and with numpy's and torch's AVX-512 paths switched off (an AVX2
# machine's kernels, emulated; said and skipped where they are this machine's own).
verify: $(STAMP)
	$(PY) -m lander verify --preset book
	$(PY) -m lander verify --preset book --kernels avx2
	@if $(PY) -m lander status --preset long --check >/dev/null; then \
	  $(PY) -m lander verify --preset long && $(PY) -m lander verify --preset long --kernels avx2; \
	else echo "verify: preset long is not complete yet (lander status --preset long)"; fi

# Chromium first: the unit tests of the browser check's rules open pages in it too. The
# smoke book first, from no smoke data (what a fresh clone's `make book PRESET=smoke` does):
# the unit tests of the report read the data it made.
test: lint browser-deps smoke-book unit
	$(PY) -m lander.book.checks browser book/_build/html
	$(MAKE) verify

bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,bench]"
	$(PY) bench/run_all.py

# GPU throughput and the paper preset's extrapolated wall time (runs, slowly, on a CPU too).
bench-gpu: $(STAMP)
	$(PY) bench/bench_gpu.py

# JupyterLab on the chapters: each notebooks/NN_*.py opens as a notebook (right-click ->
# Open With -> Jupytext Notebook); set `preset` in its parameters cell and run it.
lab: $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,ray,lab]"
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks $$([ "$$(id -u)" = 0 ] && echo --allow-root)

clean:
	rm -rf book/_build book/notebooks data/smoke data/smoke-long .pytest_cache .ruff_cache
