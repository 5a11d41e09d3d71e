# make demo / make test work on a fresh machine: they build .venv themselves.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-deps test-fast lint bench clean dataset

# pip byte-compiles the 8,000 modules it installs one after the other (31 s of CPU); compileall does it on every
# core. They are compiled here, not left to the first import: with PYTHONDONTWRITEBYTECODE set (it is, on some
# machines) a missing .pyc is compiled again by every process that imports the module. The pip the venv comes
# with installs this project (editable installs from pyproject.toml need pip 21.3): no upgrade to download first.
PIP_INSTALL := pip install -q --no-compile
COMPILE := python -m compileall -q -j0
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/$(PIP_INSTALL) -e '.[test]'
	$(BIN)/$(COMPILE) $(VENV)/lib
	touch $(STAMP)

# Bitcraze's cflib examples, unmodified, from the sdist of the installed cflib (tests/test_cflib_examples.py).
CFLIB_EXAMPLES := $(VENV)/cflib-examples
$(CFLIB_EXAMPLES)/VERSION: $(STAMP) tools/cflib_examples.py
	$(BIN)/python tools/cflib_examples.py $(CFLIB_EXAMPLES)

# MAVSDK-Python's gRPC generation (3.x, with its bundled mavsdk_server) in a venv of its own: the project's venv
# has the native 4.x binding under the same import name (tests/test_mavsdk_grpc.py).
MAVSDK3 := $(VENV)/mavsdk3
$(MAVSDK3)/.installed:
	$(PY) -m venv $(MAVSDK3)
	$(MAVSDK3)/bin/$(PIP_INSTALL) 'mavsdk==3.17.4'
	$(MAVSDK3)/bin/$(COMPILE) $(MAVSDK3)/lib
	touch $@

# Flies bundled trial S2-T4 on the emulated Crazyflie over MAVLink (emulator sped up 5x).
demo: $(STAMP)
	$(BIN)/python -m hil trajectories list
	$(BIN)/python -m hil check S2-T4
	rm -rf demo-out/S2-T4-fly
	$(BIN)/python -m hil fly S2-T4 --vehicle emulated --speed 5 --out demo-out/S2-T4-fly
	@echo "demo: report at demo-out/S2-T4-fly/report.md, plots in demo-out/S2-T4-fly/plots/"

# The whole suite, every tier (unit, sim, integration, e2e: tests/conftest.py), in one pytest run on 4 workers
# (pytest-xdist: 2 cores, but most of a flight is waiting; tests sharing a module fixture stay on one worker,
# the longest go first, the instance fixture keeps emulators off each other's ports). Any failure, or nothing
# collected (pytest's exit 5), fails.
# The three installs are built side by side (mostly downloads: the second venv does not wait for the first).
PYTEST_JOBS ?= 4
test-deps: $(STAMP) $(CFLIB_EXAMPLES)/VERSION $(MAVSDK3)/.installed
test:
	@$(MAKE) --no-print-directory -j3 test-deps
	$(BIN)/python -m pytest -q -n $(PYTEST_JOBS) --dist loadgroup

# The linters, then the unit tier only (no process, no socket, no simulation over a second): under 30 s.
# On 2 workers, not 4: each worker collects the whole suite (~10 s of CPU) and unit tests never wait, so the two
# extra workers only add collections (CPU of the unit tier, -n 0/2/4: 32/54/80 s).
FAST_JOBS ?= 2
test-fast: lint
	$(BIN)/python -m pytest -q -n $(FAST_JOBS) -m unit

# ruff and mypy as pyproject.toml configures them (mypy's files and options included: no arguments here).
lint: $(STAMP)
	$(BIN)/ruff check hil firmware_model safety mocap_bridge trajectories
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m bench

dataset: $(STAMP)
	$(BIN)/python -m trajectories.dataset --write

clean:
	rm -rf $(VENV) demo-out .pytest_cache
