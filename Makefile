# dqnrepro — `make help` lists the targets.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
EXPERIMENT ?= cartpole
ARGS ?=
# optional extras installed with the project (minatar and atari are GPL: see pyproject.toml; box2d
# is LunarLander's)
EXTRAS ?= dev,ray,submitit,optuna,minatar,atari,box2d
PORT ?= 5000
# The MLflow store: STORE=... wins, then MLFLOW_TRACKING_URI (where training sends its runs), then the
# local SQLite file. Training in `make study` goes to the same store.
STORE ?= $(or $(MLFLOW_TRACKING_URI),sqlite:///$(CURDIR)/mlflow.db)
STUDY ?=
REPORTS ?= reports
# The values a user gives reach the recipes that use them as environment variables ("$$STORE"), never
# pasted into a command line or into code: the store, its artifact root and the port are Python's to
# parse and check. Exported by those targets alone (a make test must not hand its STORE to the tests).
USER_VALUE_TARGETS := report ledger study zoo minatar ui server screenshot revisions
$(USER_VALUE_TARGETS): export STORE := $(STORE)
$(USER_VALUE_TARGETS): export REPORTS := $(REPORTS)
$(USER_VALUE_TARGETS): export PORT := $(PORT)
$(USER_VALUE_TARGETS): export EXPERIMENT := $(EXPERIMENT)
$(USER_VALUE_TARGETS): export OLD := $(OLD)
$(filter-out study,$(USER_VALUE_TARGETS)): export STUDY := $(STUDY)

# Nothing the project runs may phone home.
export MLFLOW_DISABLE_TELEMETRY := true
export RAY_USAGE_STATS_ENABLED := 0
export DO_NOT_TRACK := 1

.DEFAULT_GOAL := help
.PHONY: help install train test test-fast characterise lint report pages ledger study zoo minatar bench bench-revisions bench-learners bench-atari bench-pqn bench-gpu ui server screenshot check-install clean

help: ## list the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -v port='$(PORT)' 'BEGIN {FS = ":.*## "}; {gsub(/\$$\(PORT\)/, port, $$2); printf "  make %-10s %s\n", $$1, $$2}'

# the example plugin (its own package, found through its entry point as a user's would be)
EXAMPLE_PLUGIN := examples/dqnrepro-munchausen

$(BIN)/.installed: pyproject.toml $(EXAMPLE_PLUGIN)/pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	$(BIN)/python -m pip install --quiet --no-deps -e $(EXAMPLE_PLUGIN)
	touch $@

install: $(BIN)/.installed ## create .venv, install the project with the extras in EXTRAS (torch CPU wheel first) and the example plugin

train: install ## train the cartpole preset until solved, with a GIF of the greedy policy; says solved or not (EXPERIMENT=cartpole, ARGS="key=value ...")
	$(BIN)/python -m dqnrepro.train +experiment=$(EXPERIMENT) eval.video=true $(ARGS)

# the suite on every core (pytest-xdist; each test's folders, stores and ports are its own)
TEST_WORKERS ?= auto

test: install ## run the whole test suite on every core (learning tests included; ARGS="-k ...")
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal $(ARGS)

test-fast: install ## the inner-loop subset (-m fast: tests/conftest.py's FAST_FILES), on every core, ~2 min
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist worksteal -m fast $(ARGS)

characterise: install ## record this machine's behaviour-guard entry from the reference commit (a git worktree), for committing; ARGS="--reference <commit>" after a change of numerics its issue names
	$(BIN)/python tests/characterise.py $(ARGS)

report: install ## reports/<experiment>/report.html from MLflow, one per experiment (STORE=...; STUDY=..., EXPERIMENT=..., ARGS="--by launch" or "--smoke")
	$(BIN)/python -m analysis.report --store "$$STORE" --out "$$REPORTS" \
		$(if $(STUDY),--study "$$STUDY") $(if $(filter command line,$(origin EXPERIMENT)),--experiment "$$EXPERIMENT") $(ARGS)

pages: install ## the docs pages that quote results, from the ledger in results/ alone (no MLflow store, no training)
	$(BIN)/python -m analysis.pages

ledger: install ## add studies of an MLflow store to the ledger: STUDY=<name> [STORE=...], then make pages
	$(BIN)/python -m analysis.ledger export --store "$$STORE" --study "$$STUDY"

# The seed paper's study: its algorithm as it ran (cartpole_paper: 10 rounds x 1000 episodes), and
# the corrected and tuned presets on the same seeds 0-9, under one study name; then the report. The jobs
# queue on one lane per core (src/dqnrepro/study.py), each job's log in reports/<study>/.
study: export STUDY := $(or $(STUDY),paper10)
study: install ## the paper's 10-round study beside the corrected and tuned presets (STUDY=paper10), then its report
	@# the store is an argument of the module (checked and created there once), never pasted into code
	$(BIN)/python -m dqnrepro.study --study "$$STUDY" --logs "$$REPORTS/$$STUDY" --store "$$STORE"
	time $(BIN)/python -m analysis.report --store "$$STORE" --out "$$REPORTS" --study "$$STUDY"

zoo: install ## train what the ledger lacks of the classic-control zoo (vs SB3 / sb3-contrib, RL Zoo's settings), then docs/zoo.md (ARGS=--plan: what is missing, its cost)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	MLFLOW_TRACKING_URI="$$STORE" $(BIN)/python benchmarks/zoo.py $(ARGS)

minatar: install ## the five MinAtar games with minatar_pqn, what the ledger lacks, one seed per job, two at once, each seed into results/ and docs/minatar.md as it ends (ARGS=--plan: what is missing, its price; --commit)
	MLFLOW_TRACKING_URI="$$STORE" $(BIN)/python benchmarks/minatar_ledger.py $(ARGS)

bench: install ## dqnrepro vs SB3 DQN, A B A B (~17 min; ARGS=--quick), then time to a solved seed, 20 seeds per row (~60 min; SOLVE_ARGS) -> benchmarks/results/
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/bench.py $(ARGS)
	$(BIN)/python benchmarks/time_to_solve.py $(SOLVE_ARGS)

bench-revisions: install ## this working tree against git revision OLD on dqnrepro's bench cases, A B A B (~16 min)
	@test -n "$(OLD)" || { echo "give OLD=<git revision>, e.g. make bench-revisions OLD=HEAD~3"; exit 2; }
	$(BIN)/python benchmarks/revisions.py --old "$$OLD" $(ARGS)

bench-learners: install ## env steps/s per agent of dqn, c51, qr, iqn, noisy dqn and rainbow -> benchmarks/results/learners.md (~15 min)
	$(BIN)/python benchmarks/learners.py $(ARGS)

bench-pqn: install ## minatar_pqn against minatar_dqn on Breakout at equal wall, one core each, 5 seeds (~12 min) -> benchmarks/results/equal_wall.md
	$(BIN)/python benchmarks/equal_wall.py $(ARGS)

bench-gpu: install ## the GPU checks on a CUDA machine: tests/test_cuda.py, CartPole K = 1..1000, Pong K = 1, 8 (ARGS=--quick)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/gpu.py $(ARGS)

bench-atari: install ## what Atari costs here: nature_dqn vs SB3's DQN on Pong, minutes per 1M frames (~6 min)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	$(BIN)/python benchmarks/atari.py $(ARGS)

lint: install ## ruff, mypy and the layers of src/dqnrepro (import-linter, pyproject.toml)
	$(BIN)/lint-imports
	$(BIN)/ruff check src tests analysis benchmarks examples
	$(BIN)/ruff format --check src tests analysis benchmarks examples
	$(BIN)/mypy

# `mlflow ui` and `mlflow server` over a database, bound to 127.0.0.1 (a store that is itself a server is
# opened in a browser): python -m dqnrepro.tracking serve parses and checks the store and its artifact root.
ui: install ## MLflow UI at http://127.0.0.1:$(PORT) over the store (STORE=..., else MLFLOW_TRACKING_URI, else ./mlflow.db)
	$(BIN)/python -m dqnrepro.tracking serve --store "$$STORE" --port "$$PORT"

server: install ## a shared mlflow server at http://127.0.0.1:$(PORT): SQLite backend + artifact root, 2 processes
	$(BIN)/python -m dqnrepro.tracking serve --store "$$STORE" --port "$$PORT" --shared

screenshot: install ## docs/mlflow_sweep_<date>.png: the newest sweep's runs table in the MLflow UI (needs chromium)
	$(BIN)/python -m pip install --quiet -e ".[screenshot]"
	$(BIN)/python analysis/mlflow_ui_screenshot.py --store "$$STORE" --out docs/mlflow_sweep_$$(date +%F).png

# The console scripts from a non-editable install (pip install . into a fresh virtualenv, the config files
# as package data), run from an empty folder: help, a smoke training, its evaluation, its report.
CHECK_DIR ?= $(shell mktemp -d)
check-install: ## pip install . into a fresh venv (not editable) and run the console scripts from an empty folder
	$(PYTHON) -m venv $(CHECK_DIR)/venv
	$(CHECK_DIR)/venv/bin/python -m pip install --quiet --upgrade pip
	$(CHECK_DIR)/venv/bin/python -m pip install --quiet "$(TORCH_SPEC)"
	$(CHECK_DIR)/venv/bin/python -m pip install --quiet .
	rm -rf build
	mkdir -p $(CHECK_DIR)/run
	cd $(CHECK_DIR)/run && time ../venv/bin/dqnrepro-train --help | grep -c experiment
	cd $(CHECK_DIR)/run && ../venv/bin/dqnrepro-train +experiment=cartpole smoke=true logging.progress=false
	cd $(CHECK_DIR)/run && ../venv/bin/dqnrepro-evaluate outputs/cartpole/* --episodes 3 --video --seed 1
	cd $(CHECK_DIR)/run && ../venv/bin/dqnrepro-report --store sqlite:///$(CHECK_DIR)/run/mlflow.db --out reports
	ls $(CHECK_DIR)/run/reports/*/report.html
	@echo "check-install: the console scripts work from a non-editable install ($(CHECK_DIR))"

clean: ## remove the virtualenv, caches and local run outputs (keeps mlflow.db)
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .import_linter_cache outputs multirun reports evaluations src/*.egg-info
