# dgmap: every command a user needs, on a fresh machine. `make help` lists them.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= cpu

.PHONY: help venv test bench reproduce tasks collect train walkthrough baselines benchmark ablations tables pickplace ql beyond moving lab quick clean

help:
	@echo "make test                  create .venv, install the kit, run the whole test suite"
	@echo "make reproduce PROFILE=cpu notebooks 01-10 headless (04 in two: baselines, benchmark): data, models, benchmark, ablations, tables, pick-and-place, DiffusionQL, beyond the paper, moving targets"
	@echo "make collect PROFILE=cpu   notebook 01: expert datasets into data/PROFILE (smoke|cpu|paper)"
	@echo "make train PROFILE=cpu     notebook 02: both diffusion models, their evaluation, checkpoints/"
	@echo "make walkthrough|baselines|benchmark|ablations|tables|pickplace|ql|beyond|moving   notebooks 03|04_baselines|04_benchmark|05|06|07|08|09|10 alone"
	@echo "make lab                   JupyterLab on notebooks/ with the kit's kernel"
	@echo "make bench                 the speed benchmarks in bench/"
	@echo "make tasks                 the 3-8 arm x easy/medium/hard test task set into data/PROFILE/tasks/test"
	@echo "make quick                 the quick benchmark subset (60 tasks, dgmap and no-search) into runs/quick"

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name dgmap --display-name "dgmap (.venv)" > /dev/null
	touch $@

venv: $(VENV)/.installed

# One worker per core, each test file on one worker (its module fixtures built once); the
# smoke chain's file goes first (tests/conftest.py), the longest test beside all the others.
test: venv
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist loadfile

bench: venv
	$(PY) bench/collision.py
	$(PY) bench/expert.py
	$(PY) bench/sampling.py
	$(PY) bench/planning.py
	$(PY) bench/retiming.py
	$(PY) bench/recording.py

# Each notebook's source is notebooks/NN_name.py (py:percent). The notebook papermill runs is built
# from it first (jupytext; --update keeps the committed .ipynb's cell ids, so an unchanged source
# leaves the committed, output-free file byte-identical), then runs headless with papermill:
# notebooks/NN_name.ipynb -> $(RUNS)/NN_name.ipynb, its figures, tables and recordings in
# $(RUNS)/NN_name/, data in $(DATA)/. Make passes only the profile and the folders: each notebook
# reads its stage's settings from dgmap.experiments.profiles.get(profile) (full-size profiles
# record their artifacts in data_manifest.json and train/read the models in checkpoints/; smoke
# reads the shipped cpu models there). Each stage's time is appended to $(RUNS)/stages.tsv.
RUNS ?= runs/$(PROFILE)
DATA ?= data/$(PROFILE)
# More papermill parameters for every notebook, as papermill's -p, name, value (the suite's smoke
# chain names a manifest of its own so: its notebooks record into that file).
NB_ARGS ?=
# Notebook 03 still names its models by parameter: those of a full-size profile are its own.
WALKTHROUGH := $(if $(filter-out smoke,$(PROFILE)),-p checkpoints_profile $(PROFILE))

define notebook
	mkdir -p $(RUNS)
	$(PY) -m jupytext --quiet --to ipynb --update notebooks/$(1).py
	start=$$(date +%s); \
	$(PY) -m papermill notebooks/$(1).ipynb $(RUNS)/$(1).ipynb -k dgmap --cwd $(CURDIR) \
	  -p profile $(PROFILE) -p data_dir $(DATA) -p out_dir $(RUNS)/$(1) $(2) $(NB_ARGS) && \
	printf '%s\t%s\n' $(1) $$(( $$(date +%s) - start )) >> $(RUNS)/stages.tsv
endef

collect: venv
	$(call notebook,01_collect_data)

train: venv
	$(call notebook,02_train_models)

walkthrough: venv
	$(call notebook,03_planner_walkthrough,$(WALKTHROUGH))

# The baselines' clones and DAgger rounds (their stage's minutes apart from the benchmark's).
baselines: venv
	$(call notebook,04_baselines)

# The benchmark and the ablations resume: rerunning after an interruption loses nothing.
benchmark: venv
	$(call notebook,04_benchmark)

ablations: venv
	$(call notebook,05_ablations)

tables: venv
	$(call notebook,06_tables)

pickplace: venv
	$(call notebook,07_pick_and_place)

ql: venv
	$(call notebook,08_diffusion_ql)

beyond: venv
	$(call notebook,09_beyond_the_paper)

moving: venv
	$(call notebook,10_moving_targets)

# The whole paper on this machine and what goes beyond it, 01-10 in order (04_baselines before 04_benchmark); ends with the tables and the time per stage.
# Each stage leaves a stamp, $(RUNS)/.done/NN_name, when its notebook has finished: an
# interrupted `make reproduce` starts again at the first stage without one (and the benchmark
# and the ablations resume inside their stage). Delete a stamp to redo that stage and the ones
# after it; delete $(RUNS)/.done (or use a new RUNS) to start from scratch.
DONE = $(RUNS)/.done

$(DONE)/01_collect_data: | venv
	mkdir -p $(DONE) && rm -f $(RUNS)/stages.tsv
	$(call notebook,01_collect_data)
	touch $@

$(DONE)/02_train_models: $(DONE)/01_collect_data
	$(call notebook,02_train_models)
	touch $@

$(DONE)/03_planner_walkthrough: $(DONE)/02_train_models
	$(call notebook,03_planner_walkthrough,$(WALKTHROUGH))
	touch $@

$(DONE)/04_baselines: $(DONE)/03_planner_walkthrough
	$(call notebook,04_baselines)
	touch $@

$(DONE)/04_benchmark: $(DONE)/04_baselines
	$(call notebook,04_benchmark)
	touch $@

$(DONE)/05_ablations: $(DONE)/04_benchmark
	$(call notebook,05_ablations)
	touch $@

$(DONE)/06_tables: $(DONE)/05_ablations
	$(call notebook,06_tables)
	touch $@

$(DONE)/07_pick_and_place: $(DONE)/06_tables
	$(call notebook,07_pick_and_place)
	touch $@

$(DONE)/08_diffusion_ql: $(DONE)/07_pick_and_place
	$(call notebook,08_diffusion_ql)
	touch $@

$(DONE)/09_beyond_the_paper: $(DONE)/08_diffusion_ql
	$(call notebook,09_beyond_the_paper)
	touch $@

$(DONE)/10_moving_targets: $(DONE)/09_beyond_the_paper
	$(call notebook,10_moving_targets)
	touch $@

reproduce: venv $(DONE)/10_moving_targets
	@cat $(RUNS)/06_tables/tables.md
	@cat $(RUNS)/07_pick_and_place/table4.md
	@cat $(RUNS)/08_diffusion_ql/table5.md
	@cat $(RUNS)/09_beyond_the_paper/suite.md
	@cat $(RUNS)/10_moving_targets/moving.md
	@$(PY) -c "from dgmap.experiments import tables; print(tables.stage_table('$(RUNS)/stages.tsv'))" | tee $(RUNS)/stages.md
	$(if $(filter-out smoke,$(PROFILE)),@$(PY) -m dgmap.cli manifest add --name run-stages-$(PROFILE) --kind run --path $(RUNS)/stages.tsv)

lab: venv
	$(VENV)/bin/jupyter lab notebooks

TASKS_PER_CELL ?= 34
tasks: venv
	for n in 3 4 5 6 7 8; do for d in easy medium hard; do \
	  $(VENV)/bin/dgmap tasks --arms $$n --difficulty $$d --count $(TASKS_PER_CELL) --seed 0 \
	    --split test --out $(DATA)/tasks/test || exit 1; done; done

# The quick benchmark subset: 5 medium + 5 hard test tasks per arm count (3-8), `dgmap` and
# `no-search` with the shipped models, then the tables: about 10 minutes on 2 cores. Before and
# after a change that could move results, compare runs/quick/tables/tables.md.
QUICK ?= runs/quick
quick: venv
	for n in 3 4 5 6 7 8; do for d in medium hard; do \
	  $(VENV)/bin/dgmap tasks --arms $$n --difficulty $$d --count 5 --seed 0 --split test \
	    --out data/quick/tasks --quiet || exit 1; done; done
	for p in dgmap no-search; do \
	  $(VENV)/bin/dgmap benchmark --tasks data/quick/tasks --planner $$p --out $(QUICK)/$$p --quiet || exit 1; done
	$(VENV)/bin/dgmap tables $(QUICK)/dgmap/results.jsonl $(QUICK)/no-search/results.jsonl --out $(QUICK)/tables

clean:
	rm -rf $(VENV) .pytest_cache
