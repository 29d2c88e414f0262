# Set-up and the two everyday jobs. `make setup` is idempotent: it reinstalls only when pyproject.toml changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup demo test test-fast test-repeat bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: setup
	$(BIN)/hil demo

# Two workers on the reference 2-core machine; tests that share one emulated world stay on one worker (loadgroup).
test: setup
	$(BIN)/python -m pytest -q -n auto --dist loadgroup

# The inner loop: everything not marked slow (no scenario world, no path run with six emulated radars).
test-fast: setup
	$(BIN)/python -m pytest -q -n auto --dist loadgroup -m "not slow"

# make test on N fresh clones in a row (default 5), as CI runs it.
N ?= 5
test-repeat:
	.ci/repeat $(N)

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
