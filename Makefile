# dgmap: every command a user needs, on a fresh machine. `make help` lists them.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= cpu

.PHONY: help venv test bench reproduce tasks clean

help:
	@echo "make test       create .venv, install the kit, run the whole test suite"
	@echo "make reproduce  the main job (for now: the collision benchmark; PROFILE=$(PROFILE))"
	@echo "make bench      the speed benchmarks in bench/"
	@echo "make tasks      the 3-8 arm x easy/medium/hard test task set into data/tasks/test"

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

venv: $(VENV)/.installed

test: venv
	OMP_NUM_THREADS=1 $(PY) -m pytest -q

bench: venv
	$(PY) bench/collision.py

# The pipeline (data, training, planner, tables) lands with the later issues; until then the
# main job is the collision benchmark the planner's speed stands on.
reproduce: venv
	$(PY) bench/collision.py

TASKS_PER_CELL ?= 100
tasks: venv
	for n in 3 4 5 6 7 8; do for d in easy medium hard; do \
	  $(VENV)/bin/dgmap tasks --arms $$n --difficulty $$d --count $(TASKS_PER_CELL) --seed 0 \
	    --split test --out data/tasks/test || exit 1; done; done

clean:
	rm -rf $(VENV) .pytest_cache
