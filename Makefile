# The two commands: `make run` and `make test` set everything up themselves on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast lint bench clean clean-cache

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

# What the project is for: OCBF and SUMO's own drivers on the same traffic (merging, one
# seed, both arms in parallel), side by side; report.md and the plots in results/make-run.
run: $(STAMP)
	$(BIN)/ocbf-traffic compare merging --seeds 1 --no-progress --out results/make-run

# Every SIMD extension numpy dispatches to on this CPU: disabled, numpy runs its baseline
# loops, whose last bits can differ from the dispatched ones (AVX-512's SVML power, say).
NPY_DISPATCHED = $(shell $(BIN)/python -c "from numpy._core import _multiarray_umath as m; \
	print(' '.join(f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)))")

test: $(STAMP)
	$(BIN)/ruff check ocbf_traffic tests
	$(BIN)/pytest -q
	@# A check that holds only with this CPU's last bits fails on one of the two runs.
	NPY_DISABLE_CPU_FEATURES="$(NPY_DISPATCHED)" $(BIN)/pytest -q -m numerics -p no:cacheprovider

# The unit tests, under a minute: everything but `slow` (tests/e2e/, and in the layers'
# folders what runs SUMO for long, takes over about a second or starts yet another CLI process).
test-fast: $(STAMP)
	$(BIN)/ruff check ocbf_traffic tests
	$(BIN)/pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/ocbf-traffic bench

lint: $(STAMP)
	$(BIN)/ruff check ocbf_traffic tests

# numba's cache (next to each module); importing the package drops it by itself when any
# source changed (ocbf_traffic/kernel_cache.py). By hand: the next run recompiles, ~25 s.
clean-cache:
	find ocbf_traffic -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) results/make-run
