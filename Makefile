# make demo / make test work on a fresh machine: they build .venv themselves.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean dataset

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m hil trajectories list
	$(BIN)/python -m hil trajectories show S5-T2 --plot demo-out/S5-T2.png
	@echo "demo: plot written to demo-out/S5-T2.png"

test: $(STAMP)
	$(BIN)/python -m pytest -q; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

bench: $(STAMP)
	$(BIN)/python -m bench

dataset: $(STAMP)
	$(BIN)/python -m trajectories.dataset --write

clean:
	rm -rf $(VENV) demo-out .pytest_cache
