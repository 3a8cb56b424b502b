# dgmap: every command a user needs, on a fresh machine. `make help` lists them.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= cpu

.PHONY: help venv test bench reproduce tasks collect train lab clean

help:
	@echo "make test                  create .venv, install the kit, run the whole test suite"
	@echo "make reproduce             the main job (for now: data collection and the collision benchmark)"
	@echo "make collect PROFILE=cpu   notebook 01: expert datasets into data/PROFILE (smoke|cpu|paper)"
	@echo "make train PROFILE=cpu     notebook 02: both diffusion models, their evaluation, checkpoints/"
	@echo "make lab                   JupyterLab on notebooks/ with the kit's kernel"
	@echo "make bench                 the speed benchmarks in bench/"
	@echo "make tasks                 the 3-8 arm x easy/medium/hard test task set into data/tasks/test"

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name dgmap --display-name "dgmap (.venv)" > /dev/null
	touch $@

venv: $(VENV)/.installed

test: venv
	OMP_NUM_THREADS=1 $(PY) -m pytest -q

bench: venv
	$(PY) bench/collision.py
	$(PY) bench/expert.py
	$(PY) bench/sampling.py

# Each notebook runs headless with papermill: notebooks/NN_name.ipynb -> runs/PROFILE/NN_name.ipynb,
# its figures and recordings in runs/PROFILE/NN_name/, data in data/PROFILE/. Profiles other
# than smoke record their artifacts in data_manifest.json.
define notebook
	mkdir -p runs/$(PROFILE)
	$(PY) -m papermill notebooks/$(1).ipynb runs/$(PROFILE)/$(1).ipynb -k dgmap --cwd $(CURDIR) \
	  -p profile $(PROFILE) -p data_dir data/$(PROFILE) -p out_dir runs/$(PROFILE)/$(1) \
	  $(if $(filter-out smoke,$(PROFILE)),-p manifest data_manifest.json $(2))
endef

collect: venv
	$(call notebook,01_collect_data)

# Full-size runs ship their checkpoints in checkpoints/ and evaluate on 200 held-out tasks.
train: venv
	$(call notebook,02_train_models,-p checkpoints_dir checkpoints -p eval_tasks 200 -p conflict_states 100)

# The pipeline (training, planner, tables) lands with the later issues; until then the main
# job is the data collection and the collision benchmark the planner's speed stands on.
reproduce: collect train
	$(PY) bench/collision.py

lab: venv
	$(VENV)/bin/jupyter lab notebooks

TASKS_PER_CELL ?= 100
tasks: venv
	for n in 3 4 5 6 7 8; do for d in easy medium hard; do \
	  $(VENV)/bin/dgmap tasks --arms $$n --difficulty $$d --count $(TASKS_PER_CELL) --seed 0 \
	    --split test --out data/tasks/test || exit 1; done; done

clean:
	rm -rf $(VENV) .pytest_cache
