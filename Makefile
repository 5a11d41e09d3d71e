# make demo / make test work on a fresh machine: they build .venv themselves.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast bench clean dataset

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

# Flies bundled trial S2-T4 on the emulated Crazyflie over MAVLink (emulator sped up 5x).
demo: $(STAMP)
	$(BIN)/python -m hil trajectories list
	$(BIN)/python -m hil check S2-T4
	rm -rf demo-out/S2-T4-fly
	$(BIN)/python -m hil fly S2-T4 --vehicle emulated --speed 5 --out demo-out/S2-T4-fly
	@echo "demo: report at demo-out/S2-T4-fly/report.md, plots in demo-out/S2-T4-fly/plots/"

# The whole suite in three phases: everything but the `hil fly` sessions on 2 workers (pytest-xdist;
# tests/conftest.py keeps a module's tests on one worker, the instance fixture keeps emulators off each other's
# ports), the MAVSDK tests in a process of their own, then the flight sessions one at a time. Flights on 2
# workers beside each other and the rest took 7-8 min instead of ~9.5 but failed 3 runs in 6 on a machine
# shared with other work (a 352 ms emulator stall met a 0.2 s estimate timeout; a signed 5x session's z
# tracking 2.3x the simulation's beside a busy worker); tests/conftest.py still keeps `solo` and `bridge`
# flights off any other flight should -m flight ever run on workers. Exit 5 (nothing collected) fails.
PYTEST_JOBS ?= 2
# the modules marked `mavsdk` (tests/conftest.py _MAVSDK_MODULES), by path: collected alone, without the rest
# of the suite's imports, they pass; collected with everything and deselected by -m they did not (not yet
# understood: an import side effect on MAVSDK's asyncio/gRPC client, suspected). About 1 run in 4 the
# process was killed by an abort inside MAVSDK ("Fatal Python error: Aborted"); one seen on 2026-12-20 followed
# a failed test that left a System alive past its Mavsdk (the tests now destroy it in a context). A death by
# signal with no test failed (KICKFLIGHT_FAILURES, tests/conftest.py) runs the phase once more; a failing
# test fails at once, abort or not.
MAVSDK_TESTS := tests/test_emulate_global.py tests/test_emulate_mavsdk.py tests/test_pytest_plugin.py
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(PYTEST_JOBS) --dist loadgroup -m "not flight and not mavsdk"; rc=$$?; \
	if [ $$rc -ne 0 ]; then [ $$rc -eq 5 ] && echo "no tests collected"; exit 1; fi; \
	failed=$$(mktemp); KICKFLIGHT_FAILURES=$$failed $(BIN)/python -m pytest -q $(MAVSDK_TESTS); rc=$$?; \
	if [ $$rc -ge 128 ] && [ -s $$failed ]; then echo "MAVSDK tests: failed, then died by signal $$((rc - 128)):"; \
	  cat $$failed; rm -f $$failed; exit 1; fi; \
	if [ $$rc -ge 128 ]; then echo "MAVSDK tests: the process died by signal $$((rc - 128)) (gRPC abort), once more"; \
	  $(BIN)/python -m pytest -q $(MAVSDK_TESTS); rc=$$?; fi; rm -f $$failed; \
	if [ $$rc -ne 0 ]; then [ $$rc -eq 5 ] && echo "no tests collected"; exit 1; fi; \
	$(BIN)/python -m pytest -q -m flight; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

# The unit tests only: no processes, no sockets (marker `integration` deselected); under 30 s.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not integration"; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(BIN)/python -m bench

dataset: $(STAMP)
	$(BIN)/python -m trajectories.dataset --write

clean:
	rm -rf $(VENV) demo-out .pytest_cache
