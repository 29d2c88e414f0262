# Set-up and the two everyday jobs. `make setup` is idempotent: it reinstalls only when pyproject.toml changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup toolchain firmware flash demo lint test test-all test-fast test-stress test-channels test-realism test-restart test-repeat bench soak clean docs

setup: $(STAMP) toolchain

# The sequencer firmware's toolchain and simulator (Debian packages). A machine that has them skips apt entirely;
# as root the packages are installed, otherwise make stops with the command to run.
AVR_PACKAGES := gcc-avr avr-libc binutils-avr simavr libsimavr-dev libsimavrparts1 libelf-dev
toolchain:
	@if command -v avr-gcc >/dev/null && command -v avr-objcopy >/dev/null && command -v avr-size >/dev/null \
	    && test -f /usr/share/doc/avr-libc/copyright && test -f /usr/include/simavr/sim_avr.h \
	    && test -f /usr/include/libelf.h -o -f /usr/include/libelf/libelf.h; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing the AVR toolchain and simavr: $(AVR_PACKAGES)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(AVR_PACKAGES) >/dev/null; \
	else \
	    echo "the sequencer firmware needs the AVR toolchain and simavr; run:"; \
	    echo "  sudo apt-get update && sudo apt-get install -y $(AVR_PACKAGES)"; exit 1; \
	fi

# The boot sequencer's firmware (.elf, .hex, .eep) and its simavr harness; prints the flash and RAM use.
firmware: $(STAMP) toolchain
	@$(MAKE) --no-print-directory -C firmware/sequencer PYTHON=$(abspath $(BIN)/python)

# Writes the firmware to a board in its factory DFU bootloader; never run by the tests.
flash: firmware
	$(MAKE) -C firmware/sequencer flash PYTHON=$(abspath $(BIN)/python) SERIAL=$(SERIAL)

# uv resolves, unpacks and byte-compiles on every core (about 12 s on the 2-core machine, uv's own install included,
# where pip took 33 s, 29 s of it CPU on one core); the same packages and versions either way. pip takes over
# should uv be unavailable or fail.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	($(BIN)/python -m pip install --quiet 'uv>=0.5' && $(BIN)/uv pip install --quiet --python $(BIN)/python \
	    --compile-bytecode -e '.[test,lint,docs]') || $(BIN)/python -m pip install --quiet -e '.[test,lint,docs]'
	touch $(STAMP)

demo: setup
	$(BIN)/hil demo

# ruff (pyflakes, import order, bugbear, pyupgrade) on every Python file, mypy on the package, the fixtures and the
# board tools, and the import direction (.importlinter); CI runs it before the tests, pre-commit before every commit.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/lint-imports --no-cache

# Tests that run a whole emulated cell with its safety path (the scenario catalog, the CAN channel's, the labgrid
# place's) carry xdist_group("world"): one worker plays them one after the other (loadgroup), so one cell runs at a
# time and its real-time roles keep their share of the two cores; the other workers take the rest, which mostly
# waits on emulated devices. The world's worker sets the suite's time. The 15 slowest tests are listed at the end.
# make test leaves out the world scenes marked `long` (the working cell's, the figure-eight, the long restart scenes,
# a scenario through the labgrid place, seven of the CAN faults' world scenes), to keep its 5 minutes with set-up;
# make test-all plays everything.
WORKERS ?= 3
test: setup firmware
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup --durations=15 -m "not long" \
	    --ignore=tests/scenarios/test_realism_scenarios.py

# Everything: make test's suite, the `long` world scenes and the realistic sensor's hardest scenes (~9 min).
test-all: setup firmware
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup --durations=15

# The stop path against the realistic sensor's hardest scenes (a metal wall, a still person): ~1 min.
test-realism: setup firmware
	$(BIN)/python -m pytest -q tests/scenarios/test_realism_scenarios.py

# The inner loop: everything not marked slow (no scenario world, no path run with six emulated radars).
test-fast: setup firmware
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup -m "not slow"

# Every scenario with the stops on each channel alone and on both (make test plays them on both); ~4 min each.
test-channels: setup firmware
	@for c in rtde can both; do echo "== stop channel $$c"; \
	    HIL_STOP_CHANNEL=$$c $(BIN)/python -m pytest -q tests/scenarios/test_scenarios.py \
	        tests/scenarios/test_can_channel.py || exit 1; done

# Every restart scene (a person standing still near the arm 3 s and 10 s, with and without micro-motion, a slow step
# out, one still beside a walker), judged strictly; make test plays only still_3s (the rest ~1.5 min here).
test-restart: setup firmware
	$(BIN)/python -m pytest -q -s tests/scenarios/test_scenarios.py -k lost_near_the_arm

# make test beside two CPU-bound processes (`.ci/hogs`): a verdict that depends on the host's speed shows here.
test-stress:
	.ci/hogs 2 $(MAKE) --no-print-directory test

# .ci/run (lint, then test) on N fresh clones in a row (default 5), as CI runs it, beside HOGS CPU hogs (default 0);
# prints per test how many runs failed it.
N ?= 5
HOGS ?= 0
test-repeat:
	.ci/repeat $(N) --hogs $(HOGS)

# The docs site (mkdocs.yml), built strictly into build/site: a broken link or anchor, a page outside the nav, a
# command without its reference page (docs/hooks/argparse_reference.py) or a missing picture fails it. The demo's
# pictures and summaries come from real `hil demo` runs, made again whenever the package's code changed. A run whose
# verdict fails (exit 1: on a loaded machine the path stops more than the scenario expects) is kept with a warning,
# and its page shows that verdict with the run's load; any other failure stops the build. DEMO_JOBS=2 plays the two
# at once.
DEMO_PICTURES := approach_leave radar_loss
DEMO_JOBS     ?= 1
HIL_SOURCES   := $(shell find hil -name '*.py' -o -name '*.toml' -o -name '*.cfg') rigs/emulated.toml
DEMO_FILES    := $(foreach s,$(DEMO_PICTURES),docs/figures/demo/$(s).png docs/figures/demo/$(s).txt)
docs: $(STAMP)
	@$(MAKE) --no-print-directory -j$(DEMO_JOBS) $(DEMO_FILES)
	$(BIN)/mkdocs build --strict --quiet

# One run: its picture and its summary (stdout, then the wall time and the load); stderr beside it in build/.
docs/figures/demo/%.png docs/figures/demo/%.txt: $(HIL_SOURCES) | $(STAMP)
	@rm -rf build/docs-demo/$* && mkdir -p build/docs-demo/$* $(@D)
	@echo "hil demo --scenario $* (for the docs)"
	@start=$$(date +%s); $(BIN)/hil demo --scenario $* --out build/docs-demo/$* > build/docs-demo/$*.txt \
	    2> build/docs-demo/$*.err; rc=$$?; \
	echo "wall time $$(( $$(date +%s) - start )) s; load average $$(cut -d' ' -f1-3 /proc/loadavg) after it, $$(nproc) cores" \
	    >> build/docs-demo/$*.txt; \
	if [ $$rc = 1 ] && grep -q '^verdict: FAIL' build/docs-demo/$*.txt; then \
	    echo "warning: hil demo --scenario $*: $$(grep '^verdict' build/docs-demo/$*.txt)"; \
	elif [ $$rc != 0 ]; then tail -n 25 build/docs-demo/$*.txt build/docs-demo/$*.err; exit 1; fi
	cp build/docs-demo/$*/$*.png docs/figures/demo/$*.png
	cp build/docs-demo/$*.txt docs/figures/demo/$*.txt

bench: setup
	@for b in $(filter-out bench/bench_soak.py,$(wildcard bench/bench_*.py)); do \
	    echo "== $$b"; $(BIN)/python $$b || exit 1; done

# The soak runs the whole emulated world for SOAK_MINUTES (an hour by default): not part of `make bench`.
SOAK_MINUTES ?= 60
soak: setup
	$(BIN)/python bench/bench_soak.py --minutes $(SOAK_MINUTES)

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis firmware/sequencer/build docs/figures/demo
