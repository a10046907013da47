# collapse: set-up, demo, tests and benchmarks. Needs only Python >= 3.11 with venv; everything else comes from PyPI.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
DEMO   := demo-out

.PHONY: demo test test-fast test-nojit test-slow bench install clean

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

## test: the default suite (compiled kernels), then the fast subset with numba's JIT disabled
test: $(STAMP)
	$(BIN)/python -m pytest -q
	NUMBA_DISABLE_JIT=1 $(BIN)/python -m pytest -q -m "not slow and not jit"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

## bench: speed figures (run on demand, not in CI)
bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .hypothesis
	find . -name __pycache__ -prune -exec rm -rf {} +
