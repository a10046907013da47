# collapse: set-up, demo, tests and benchmarks. Needs only Python >= 3.11 with venv; everything else comes from PyPI.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
DEMO   := demo-out

WHEEL_VENV := dist/venv

.PHONY: demo test test-compiled test-nojit test-slow test-wheel bench install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

## demo: the main job in seconds — Fig. 3 (collapse region) and Fig. 2 (a three-body collapse), CSV + PNG in demo-out/
demo: $(STAMP)
	$(BIN)/collapse eigen --r 0.1 --eta 0.05 --theta 84.8 --I 1.5
	$(BIN)/collapse region --I 1.5 --out $(DEMO)/region
	$(BIN)/collapse three-body --r 0.1 --eta 0.05 --theta 84.8 --I 1.5 --out $(DEMO)/three-body
	@echo "wrote $(DEMO)/region and $(DEMO)/three-body (CSV, PNG, metadata.json)"

## test: compile every kernel once (`collapse warmup`: one process, no two test processes compiling the same kernel
## at once), then the default suite with compiled kernels (test-compiled) and the kernels as plain Python
## (test-nojit) side by side, two jobs (each one's output is printed whole when it ends)
test: $(STAMP)
	$(BIN)/collapse warmup -q
	@$(MAKE) --no-print-directory -j2 --output-sync=target test-compiled test-nojit

test-compiled: $(STAMP)
	$(BIN)/python -m pytest -q

## test-nojit: NUMBA_DISABLE_JIT=1 on the tests that run kernels in the test process (marker `kernels`, from
## tests/conftest.py KERNEL_MODULES), leaving out those whose cost is an mpmath reference (the same either way)
NOJIT_MARKERS := kernels and not slow and not jit and not mpmath_reference
test-nojit: $(STAMP)
	NUMBA_DISABLE_JIT=1 $(BIN)/python -m pytest -q -m "$(NOJIT_MARKERS)"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

## test-wheel: what a user gets from a plain install. Build the sdist and the wheel (the wheel from the sdist),
## check their contents, install the wheel into a fresh venv with the runtime dependencies only (no extras), then
## run `collapse warmup`, every command's --help and a small real run of each from outside the source tree.
## The build and the venv are reused while no tracked source file changed (dist/.built, dist/venv/.installed), so a
## second `make test-wheel` only re-runs the checks.
SOURCES := $(shell git ls-files collapsecli pyproject.toml MANIFEST.in README.md 2>/dev/null)

dist/.built: $(SOURCES) | $(STAMP)
	rm -rf dist
	$(BIN)/python -m build --quiet --outdir dist .
	touch $@

$(WHEEL_VENV)/.installed: dist/.built
	rm -rf $(WHEEL_VENV)
	$(PYTHON) -m venv $(WHEEL_VENV)
	$(WHEEL_VENV)/bin/python -m pip install --quiet --no-compile dist/*.whl
	touch $@

test-wheel: dist/.built $(WHEEL_VENV)/.installed
	COLLAPSE_WHEEL="$$(ls dist/*.whl)" COLLAPSE_SDIST="$$(ls dist/*.tar.gz)" \
	    $(BIN)/python -m pytest -q -m slow -p no:cacheprovider tests/test_install.py -k built
	sh .ci/smoke-wheel $(WHEEL_VENV) dist/smoke

## bench: speed figures (run on demand, not in CI)
bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(DEMO) dist build .pytest_cache .hypothesis
	find . -name __pycache__ -prune -exec rm -rf {} +
