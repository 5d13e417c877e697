# calibkit — the few commands a user needs. Works on a machine with only python3 and make.
#   make demo             virtual cell -> every notebook, headless -> PDF report (demo_out/)
#   make test             the test suite (executes the notebooks in smoke mode)
#   make lab              JupyterLab on notebooks/
#   make clean-notebooks  strip outputs and execution counts from notebooks/*.ipynb

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo_out
# Jupyter refuses to start as root without this (containers, CI machines).
LAB_FLAGS ?= $(if $(filter 0,$(shell id -u)),--allow-root)

.PHONY: demo demo-smoke test lab clean-notebooks env

# (Re)install when .venv is missing or environment.txt / pyproject.toml changed since.
$(STAMP): environment.txt pyproject.toml
	@test -x $(BIN)/python || { echo "creating $(VENV) with $(PYTHON)"; $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --disable-pip-version-check -r environment.txt
	@touch $(STAMP)

env: $(STAMP)

demo: $(STAMP)
	$(BIN)/calibkit demo --out $(DEMO)

demo-smoke: $(STAMP)
	$(BIN)/calibkit demo --out $(DEMO) --smoke

test: $(STAMP)
	$(BIN)/python -m pytest

lab: $(STAMP)
	@test -f $(DEMO)/cell/cell.yaml || $(BIN)/calibkit new $(DEMO)/cell --robot ur10e --virtual --seed 7
	$(BIN)/jupyter lab --notebook-dir=notebooks $(LAB_FLAGS)

clean-notebooks: $(STAMP)
	$(BIN)/python -m calibkit.workflow.notebook strip notebooks/*.ipynb

