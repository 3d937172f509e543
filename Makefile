# crank-monitor: two commands, `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TMPENV := $(CURDIR)/.tmp-env

# Keep every cache and config inside the checkout (no writes to ~), no analytics.
# numba's cache does not notice a changed callee in another module: key it on the sources
SRC_HASH := $(shell find monitor replay -name '*.py' -print0 2>/dev/null | sort -z | xargs -0 cat | sha1sum | cut -c1-12)
export NUMBA_CACHE_DIR   := $(TMPENV)/numba-$(SRC_HASH)
export MPLCONFIGDIR      := $(TMPENV)/mpl
export XDG_CONFIG_HOME   := $(TMPENV)/config
export XDG_DATA_HOME     := $(TMPENV)/data
export XDG_CACHE_HOME    := $(TMPENV)/cache
# rerun 0.41 ignores RERUN_TELEMETRY; analytics are off because the XDG config dir is a
# private one (the sinks write analytics.json disabled there)
export OPENBLAS_NUM_THREADS := 1
export MPLBACKEND        := Agg

.PHONY: lint test bench demo install clean test-slow soak diagnose-eval foreign-eval genset paper-lesson

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) (or set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@mkdir -p $(TMPENV)
	@touch $(STAMP)

install: $(STAMP)

# ruff on everything, mypy on the physics (clean: keep it so)
lint: $(STAMP)
	$(VENV)/bin/ruff check monitor replay benchmarks tests
	$(PY) -m mypy monitor/engine monitor/dynamics --ignore-missing-imports --follow-imports=silent

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

soak: $(STAMP)
	$(PY) -m pytest -q -m soak

bench: $(STAMP)
	@mkdir -p benchmarks/results
	$(PY) -m benchmarks.run --out benchmarks/results

demo: $(STAMP)
	@mkdir -p out
	$(VENV)/bin/monitor replay recordings/m202_3000rpm_wot.mcap --log out/demo --overwrite-log --save out/demo.rrd --diagnose-every 2

diagnose-eval: $(STAMP)
	$(PY) -m monitor.evaluate.diagnosis --n 50 --out benchmarks/results/diagnose_eval
	$(PY) -m monitor.evaluate.diagnosis --n 20 --variant other --out benchmarks/results/diagnose_eval_other
	$(PY) -m monitor.evaluate.diagnosis --n 20 --variant production --out benchmarks/results/diagnose_eval_production

# the 8 foreign-bench recordings (../shared/data/foreign-bench, not in the repository; skipped when absent)
foreign-eval: $(STAMP)
	$(PY) -m benchmarks.foreign_eval --out benchmarks/results/foreign_eval

genset: $(STAMP)
	$(PY) -m benchmarks.genset_study

# the genset load points through import-daq / identify / diagnose (../shared/data/tue-genset; skipped when absent)
genset-product: $(STAMP)
	$(PY) -m benchmarks.genset_product --out benchmarks/results/genset_product

paper-lesson: $(STAMP)
	$(PY) -m benchmarks.paper_lesson

clean:
	rm -rf $(TMPENV) .pytest_cache build *.egg-info
