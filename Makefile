# walkbench: every command creates .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# Installed before the project so that pip never resolves torch itself (an unpinned
# torch can pull a multi-GB CUDA build). Override, e.g. TORCH_SPEC="torch==2.5.1".
TORCH_SPEC ?= torch==2.13.0

BUDGET ?= smoke
SEEDS ?=
ENVS ?=
STUDY ?= components
RESULTS ?= results

export SDL_VIDEODRIVER ?= dummy

ABLATION_ARGS = --budget $(BUDGET) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(ENVS),--envs $(ENVS)) --out $(RESULTS)

.PHONY: venv test lint bench report ablation-smoke \
	ablation-components ablation-init ablation-warmup ablation-hidden ablation-shaping \
	ablation-failure-replay ablation-adaptive-weight ablation-bc-alpha ablation-schedule \
	ablation-memory ablation-all

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install "$(TORCH_SPEC)"
	$(PY) -m pip install -e ".[dev]"
	touch $@

venv: $(VENV)/.installed

test: venv
	$(PY) -m pytest

lint: venv
	$(PY) -m ruff check algos ablations analysis tests
