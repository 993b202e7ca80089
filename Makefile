# tinav: two commands from a fresh clone.
#   make demo   - create .venv, install, generate the small dataset, replay its expert, render views,
#                 train a quick BG-CMA (the pipeline), evaluate it and the shipped Graph-CMA on val_unseen,
#                 and film the shipped Graph-CMA on the first val_unseen episode it completes (demo.mp4)
#   make test   - create .venv if missing, install, run the default test suite
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out/demo
DATA   ?= DATA

.PHONY: demo test test-slow bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# The CPU build of torch first: a bare or open-ended torch would pull a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	# A folder without the marker is an interrupted or older generation: replaced as a whole.
	test -f $(DATA)/tinav_dataset.json || $(PY) -m tinav.data generate --out $(DATA) --preset small --force
	$(PY) -m tinav.data replay $(DATA) --split val_unseen
	$(PY) -m tinav.views --out $(OUT)
	test -f runs/demo/last.pt || $(PY) -m tinav.train --model bg-cma --data $(DATA) --out runs/demo --preset demo
	# Both agents' metrics on the small dataset's val_unseen: the brief one, and the Graph-CMA shipped with tinav
	# (trained on benchmark v2; python -m tinav.agent.zoo list).
	$(PY) -m tinav.eval --data $(DATA) --split val_unseen --checkpoint runs/demo/last.pt --name "brief bg-cma (make demo)" --out $(OUT)/eval_brief_bg-cma.json
	$(PY) -m tinav.eval --data $(DATA) --split val_unseen --agent graph-cma-r2r --out $(OUT)/eval_graph-cma-r2r.json
	$(PY) -m tinav.demo --data $(DATA) --split val_unseen --agent graph-cma-r2r --first-success --out demo.mp4
	@echo "demo video: $(CURDIR)/demo.mp4"

test: $(STAMP)
	# The slowest tests are listed, to keep the suite under 15 minutes on a 2-core machine.
	$(PY) -m pytest -q --durations=15

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) -m tinav.bench render --json

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf out .pytest_cache
