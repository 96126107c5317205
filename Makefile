# uarl: `make paper` regenerates every figure and table at paper scale; `make test` runs the
# test suite (with a smoke run of every notebook). Both create the environment if missing.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# pytest-xdist processes for make test: a file's tests stay in one process, in their order (--dist loadfile)
TEST_WORKERS ?= 2
STAMP := $(VENV)/.uarl-installed
NOTEBOOKS := $(sort $(basename $(notdir $(wildcard notebooks/[0-9][0-9]_*.py))))

.PHONY: env paper v1 figures smoke test bench report lab clean clean-smoke
.DEFAULT_GOAL := help

help:
	@echo "make paper   - the second edition at paper scale (figures/, results/paper/; its runs only after the committed pre-registration)"
	@echo "make v1      - the first study at paper scale (results/v1/figures, results/v1/)"
	@echo "make figures - the studies' figures and tables from their committed run records (results/v1/, results/paper/), no training"
	@echo "make smoke   - every notebook at tiny scale (build/smoke/)"
	@echo "make test    - pytest, including a smoke run of every notebook"
	@echo "make bench   - speed benchmarks (printed, and build/bench/bench.json)"
	@echo "make report  - the executed paper notebooks as a static HTML site (build/paper/report/index.html)"
	@echo "make lab     - JupyterLab on notebooks/ (the .py sources open as notebooks)"
	@echo "make env     - only create the environment ($(VENV))"

$(STAMP): requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name uarl --display-name "Python (uarl)"
	touch $@

env: $(STAMP)

# One executed notebook per (profile, notebook); each depends on its source, the profile's
# parameters and the notebook before it. Artifacts with an identical manifest are reused.
define NOTEBOOK_RULE
build/%/notebooks/$(1).ipynb: notebooks/$(1).py params/%.yaml $(2) | $(STAMP)
	$(BIN)/python -m uarl.notebook $(1) --profile $$*
endef
$(foreach i,$(shell seq 1 $(words $(NOTEBOOKS))),$(eval $(call NOTEBOOK_RULE,$(word $(i),$(NOTEBOOKS)),$(if $(filter 1,$(i)),,build/%/notebooks/$(word $(shell expr $(i) - 1),$(NOTEBOOKS)).ipynb))))

paper: $(foreach n,$(NOTEBOOKS),build/paper/notebooks/$(n).ipynb)
v1: $(foreach n,$(NOTEBOOKS),build/v1/notebooks/$(n).ipynb)
smoke: $(foreach n,$(NOTEBOOKS),build/smoke/notebooks/$(n).ipynb)

# The studies' results (07) and competence tables (08) from their committed records alone: minutes,
# no data, networks or training, the studies side by side (uarl.procedures.figures). The first study
# (profile v1: results/v1/runs -> results/v1/figures), the second edition (profile paper:
# results/paper/runs -> figures/) and SAC's (paper_sac) once they have records; while one
# is in progress, 07 reads the runs recorded so far (an interim view: every verdict names the seeds it
# has); SEEDS restricts it further (recorded in figures/manifests/07_results.json): make figures SEEDS="[0,1,2]"
figures: | $(STAMP)
	@$(BIN)/python -m uarl.procedures.figures $(if $(SEEDS),--seeds "$(SEEDS)")

# --durations: the slowest tests in every log (CI's included), so the suite's cost stays in sight (limit 15 min)
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=15 tests

bench: $(STAMP)
	$(BIN)/python -m uarl.bench

# The executed notebooks of a profile as HTML (make report PROFILE=smoke for the smoke run's)
report: | $(STAMP)
	$(BIN)/python -m uarl.report --profile $(or $(PROFILE),paper)

lab: $(STAMP)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-lab.txt
	cd notebooks && ../$(BIN)/jupyter lab $$([ "$$(id -u)" = 0 ] && echo --allow-root)

clean-smoke:
	rm -rf build/smoke

clean:
	rm -rf build
