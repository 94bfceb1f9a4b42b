# rgbaz: `make` lists the targets.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
RGBAZ  := $(VENV)/bin/rgbaz
STAMP  := $(VENV)/.installed

.DEFAULT_GOAL := help
.PHONY: help setup aot demo test test-fast slow-list bench samples lint clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,bench,aot,lint,dask]'
	@touch $(STAMP)

# the ahead-of-time kernels (rgbaz/kernels/aot_build.py): the build itself decides whether it is
# stale (kernel sources, Python, numpy, numba, CPU), in about 0.2 s when it is not.  A failed build
# is a warning (commands use numba's JIT) unless RGBAZ_REQUIRE_AOT=1, which makes it an error (CI)
aot: $(STAMP)  ## build the ahead-of-time kernels if they are missing or stale
	@$(PY) -m rgbaz.kernels.aot_build --if-stale
	@# byte-compile: an editable install is otherwise compiled on every run when
	@# PYTHONDONTWRITEBYTECODE is set (about 35 ms of each command's start-up)
	@$(PY) -m compileall -q rgbaz

setup: $(STAMP) aot  ## create .venv, install rgbaz with test and bench extras, compile the kernels

demo: $(STAMP) aot  ## composite the sample stacks into demo/ (EXR + PNG previews)
	$(PY) -m rgbaz.apps.demo sample_layers demo

test: $(STAMP) aot  ## run the test suite
	$(PY) -m pytest -q

test-fast: $(STAMP) aot  ## tests without the slow ones (those marked, and tests/slow_tests.txt's)
	$(PY) -m pytest -q -m "not slow"

slow-list: $(STAMP) aot  ## time the whole suite and rewrite tests/slow_tests.txt (the tests test-fast leaves out)
	$(PY) -m pytest -q -p no:cacheprovider --durations=0 --durations-min=0.3 > .slow-list.log || true
	$(PY) tests/slow_list.py .slow-list.log
	@rm -f .slow-list.log

bench: $(STAMP) aot  ## kernels against the memory floor, whole processes, shots, cards and EXR writing next to oiiotool (writes bench-out/)
	$(PY) benchmarks/run.py --out bench-out
	$(PY) benchmarks/exr_write.py --out bench-out
	$(PY) benchmarks/shots.py --out bench-out
	$(PY) benchmarks/cards.py --out bench-out
	$(PY) benchmarks/startup.py > bench-out/startup.md

samples: $(STAMP)  ## regenerate sample_layers/ (deterministic)
	$(PY) sample_layers/generate.py

lint: $(STAMP)  ## ruff (pyflakes, pycodestyle, bugbear, pyupgrade; config in pyproject.toml)
	$(VENV)/bin/ruff check .

clean:  ## remove the venv and outputs
	rm -rf $(VENV) demo bench-out .pytest_cache rgbaz/kernels/_aot_kernels*
