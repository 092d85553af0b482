# walkbench: every command creates .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# Installed before the project so that pip never resolves torch itself (an unpinned
# torch can pull a multi-GB CUDA build). Override, e.g. TORCH_SPEC="torch==2.5.1".
TORCH_SPEC ?= torch==2.13.0
# Exact versions of every other dependency, those the committed reports were made with
# (see constraints.txt); CONSTRAINTS= (empty) lets pip choose, or name your own file. The
# pins apply on the Python version each line names; elsewhere pip resolves pyproject.toml's
# ranges (ray[tune]'s is bounded to the versions tested; see pyproject.toml).
CONSTRAINTS ?= constraints.txt
# What only torch needs: left to the TORCH_SPEC install, so that another torch still installs.
TORCH_ONLY = torch jinja2 markupsafe mpmath networkx sympy

BUDGET ?= smoke
SEEDS ?=
ENVS ?=
STUDY ?= components
RESULTS ?= results
# The report's solved return; empty: the envs' registered one (300 for the walkers). An env
# that registers none (Pendulum-v1) needs it, e.g. THRESHOLD=-200.
THRESHOLD ?=
REPORT_ARGS = $(if $(THRESHOLD),--threshold $(THRESHOLD))

# Rendering (GIFs) runs headless.
export SDL_VIDEODRIVER ?= dummy

ABLATION_ARGS = --budget $(BUDGET) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(ENVS),--envs $(ENVS)) --out $(RESULTS)

.PHONY: venv constraints test test-fast lint bench report check-reports readme flags walker \
	walker-report hardcore-report hardcore-falls hardcore-bc hardcore-bc-falls \
	hardcore-bc-report ablation-smoke design-card \
	design-card-reports design-card-baseline design-card-keep

$(VENV)/.installed: pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install "$(TORCH_SPEC)"
	$(PY) -m pip install $(if $(CONSTRAINTS),-c "$(CONSTRAINTS)") -e ".[dev]"
	touch $@

venv: $(VENV)/.installed

# Rewrite constraints.txt from this venv (after make check-reports passes in it): every
# installed distribution but walkbench and what only torch needs, for this Python version.
constraints: venv
	@pyver=$$($(PY) -c 'import sys; print("%d.%d" % sys.version_info[:2])'); \
	{ sed -n '/^#/p' constraints.txt; \
	  $(PY) -m pip freeze --exclude-editable \
	    | grep -v -i -E '^($(shell echo $(TORCH_ONLY) | tr ' ' '|'))==' \
	    | sed "s/\$$/ ; python_version == \"$$pyver\"/"; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

# Every test, the slow ones too (learning, Ray Tune end to end), spread over every core one
# module at a time, the slow modules first (tests/conftest.py); pytest's exit status is make's.
test: venv
	$(PY) -m pytest -n auto --dist loadfile --no-loadscope-reorder

# The tests not marked slow, for the edit-test loop, spread over every core by pytest-xdist
# (about 100 s on 2 idle cores; one at a time they take about 3 minutes).
test-fast: venv
	$(PY) -m pytest -m "not slow" -n auto

lint: venv
	$(PY) -m ruff check algos ablations analysis bench tests

bench: venv
	$(PY) -m bench

# From a fresh run's tables when $(RESULTS)/$(STUDY) exists; otherwise the committed report
# reports/$(STUDY) is regenerated from the tables in its own folder.
report: venv
	@if [ -d "$(RESULTS)/$(STUDY)" ]; then \
		echo "report of $(RESULTS)/$(STUDY)"; \
		$(PY) -m analysis report $(RESULTS)/$(STUDY) --out reports/$(STUDY) $(REPORT_ARGS); \
	else \
		echo "no $(RESULTS)/$(STUDY): regenerating reports/$(STUDY) from its committed tables"; \
		$(PY) -m analysis regenerate reports/$(STUDY); \
	fi

# Every committed report must equal a fresh regeneration from its committed tidy table, and
# the studies that share the td3-fork-bc baseline hold one run of it per seed.
check-reports: venv
	$(PY) -m pytest -q tests/test_reports_current.py tests/test_reports_shared_baseline.py

# README.md's generated headline and reports/README.md, from the committed reports;
# algos/README.md's flags and components tables, from TD3Config and algos/components;
# ablations/README.md's studies table, from the studies.
readme: venv
	$(PY) -m analysis readme
	$(PY) -m algos.tools.flags
	$(PY) -m ablations.study_table

flags: venv
	$(PY) -m algos.tools.flags

# The long run: td3-fork-bc on BipedalWalker-v3, 2 seeds, each until the mean return of its
# last 100 training episodes reaches 300 (at most 400k steps); then its report and GIF.
WALKER_RUNS = $(RESULTS)/walker/components
walker: venv
	$(PY) -m ablations run components --budget quick --variants td3-fork-bc \
		--envs BipedalWalker-v3 --seeds 2 --steps 400000 --set target_return=300 \
		--out $(RESULTS)/walker
	$(MAKE) walker-report

walker-report: venv
	for s in 0 1; do \
		$(PY) -m algos.evaluate $$(ls -d $(WALKER_RUNS)/runs/*_s$${s}_*) --actor final \
			--episodes 1 --export-actor reports/walker/actor_seed$$s.pt \
			$$( [ $$s = 0 ] && echo --gif reports/walker/walker.gif --gif-every 3 --gif-width 360 ) \
			|| exit $$?; \
	done
	$(PY) -m analysis walker $(WALKER_RUNS) --out reports/walker --same-config reports/components

# The Hardcore study: td3-fork and td3-fork-bc on BipedalWalkerHardcore-v3, seeds 0 and 1, at
# the paper budget (1800 episodes or 3M steps), run outside the repository (hours; re-running
# the command resumes it):
#   python -m ablations run components --budget paper --envs BipedalWalkerHardcore-v3 \
#       --seeds 2 --variants td3-fork td3-fork-bc --out ../runs/hardcore
# hardcore-report exports the finished runs' tables (it refuses runs still training: their
# progress page is python -m ablations.progress) and writes reports/hardcore from them and
# the fall evaluation committed there. hardcore-falls runs that evaluation: every run's best and
# final actors on HARDCORE_EPISODES fixed courses, and a GIF per arm (about 16 minutes of one
# free core at 100 courses; HARDCORE_JOBS actors at once). An actor whose file it already
# evaluated there on the same courses is not run again (--reuse): run it as runs finish.
HARDCORE_RUNS ?= ../runs/hardcore/components
HARDCORE_EPISODES ?= 100
HARDCORE_JOBS ?= 1
hardcore-report: venv
	$(PY) -m ablations export $(HARDCORE_RUNS) --out $(RESULTS)/hardcore
	$(PY) -m analysis hardcore $(RESULTS)/hardcore --out reports/hardcore

hardcore-falls: venv
	$(PY) -m algos.tools.falls $(HARDCORE_RUNS)/runs/*/ --episodes $(HARDCORE_EPISODES) \
		--jobs $(HARDCORE_JOBS) --reuse --gif --out reports/hardcore

# The Hardcore BC study (studies/hardcore-bc.toml): td3-fork against td3-fork-bc, against
# td3-fork-bc with a clone term four times weaker (alpha 10) and with the Q-filtered clone
# term, group-sequential from 2 to at most 6 seeds per arm at the paper budget, outside the
# repository (about 2.5 hours of a core per run; re-running the command resumes). The
# finished looks reuse the committed runs (reports/hardcore, reports/hardcore-bc), and any
# finished runs of the same configs in exported study folders below HARDCORE_BC_RUNS.
HARDCORE_BC_RUNS ?= ../runs/hardcore-bc
HARDCORE_BC_REUSE ?= $(patsubst %/meta.json,%,$(wildcard $(HARDCORE_BC_RUNS)/*/meta.json))
hardcore-bc: venv
	$(PY) -m ablations run hardcore-bc --budget paper --envs BipedalWalkerHardcore-v3 \
		--seeds 2 --until-decided --max-seeds 6 --cpus-per-trial 1 \
		--reuse reports $(HARDCORE_BC_REUSE) --out $(HARDCORE_BC_RUNS) $(ABLATION_EXTRA)

# hardcore-bc-falls: the fall evaluation of every finished run below HARDCORE_BC_RUNS (the
# study's own and those of any exported study folder there). The committed reports
# keep their fall tables but not every run's actor files, so the episodes of every run not
# found there are carried over as they are (--carry): first from reports/hardcore-bc's own
# earlier evaluation, then from reports/hardcore. hardcore-bc-report writes
# reports/hardcore-bc from the study's finished looks and that evaluation (after each look:
# its report so far; HARDCORE_BC_NOTE, a line under its title, says what is still training).
HARDCORE_BC_FINISHED = $(patsubst %/actor.pt,%/,$(wildcard $(HARDCORE_BC_RUNS)/*/runs/*/actor.pt \
	$(HARDCORE_BC_RUNS)/hardcore-bc/looks/*/hardcore-bc/runs/*/actor.pt))
hardcore-bc-falls: venv
	$(PY) -m algos.tools.falls $(HARDCORE_BC_FINISHED) --episodes $(HARDCORE_EPISODES) \
		--jobs $(HARDCORE_JOBS) --reuse --gif --carry reports/hardcore-bc reports/hardcore --out reports/hardcore-bc

HARDCORE_BC_NOTE ?=
hardcore-bc-report: venv
	$(PY) -m analysis report $(HARDCORE_BC_RUNS)/hardcore-bc --out reports/hardcore-bc \
		$(if $(HARDCORE_BC_NOTE),--note "$(HARDCORE_BC_NOTE)")

# The design card's studies, group-sequential (ablations/README.md, "Until decided"): each on
# BipedalWalker-v3 at 150k steps, from its committed 3 seeds (look 1, reused from reports/)
# to at most 10 seeds per arm, one study after another with one --out, so that each new
# td3-fork-bc baseline seed trains once and the later studies reuse it. Hours of both
# cores; re-running the command resumes where it stopped. design-card-reports writes
# reports/STUDY of each study with a finished look (after each look, its report so far).
SEQUENTIAL_RUNS ?= ../runs/sequential
SEQUENTIAL_STUDIES ?= shaping hidden warmup init
design-card: venv
	for study in $(SEQUENTIAL_STUDIES); do \
		$(PY) -m ablations run $$study --budget quick --envs BipedalWalker-v3 --steps 150000 \
			--until-decided --reuse reports --cpus-per-trial 1 --out $(SEQUENTIAL_RUNS) \
			$(ABLATION_EXTRA) || exit $$?; \
	done

design-card-reports: venv
	for study in $(SEQUENTIAL_STUDIES); do \
		if [ -f $(SEQUENTIAL_RUNS)/$$study/meta.json ]; then \
			$(PY) -m analysis report $(SEQUENTIAL_RUNS)/$$study --out reports/$$study || exit $$?; \
		fi; \
	done

# The design card's finished runs that no report holds yet (a look still running, baseline
# seeds trained ahead), exported to reports/pending-runs: committed, `--reuse reports` finds
# them, so a new machine does not train them again (ablations/README.md, "Finished runs kept
# in the repository"). Run it after design-card-reports, which may have reported some.
design-card-keep: venv
	$(PY) -m ablations keep $(SEQUENTIAL_RUNS) --out reports/pending-runs

# The baseline's later seeds, trained ahead of the looks that need them: td3-fork-bc at
# 150k steps, one command and folder per seed under SEQUENTIAL_RUNS, so each can be reused
# as soon as it ends. Every study reuses them (the baseline runs while any comparison is
# open), so this fills a core the looks leave idle: run it beside
# `make design-card ABLATION_EXTRA="--max-concurrent 1"`. The furthest seed first, where
# the looks arrive last; a seed a study has already trained, or that reports/ holds (a report,
# or reports/pending-runs: see design-card-keep), is reused from it, not run.
BASELINE_SEEDS ?= 9 8 7 6 5
BASELINE_REUSE = $(if $(wildcard $(SEQUENTIAL_RUNS)/*/meta.json),$(SEQUENTIAL_RUNS))
design-card-baseline: venv
	for seed in $(BASELINE_SEEDS); do \
		$(PY) -m ablations run components --budget quick --envs BipedalWalker-v3 --steps 150000 \
			--variants td3-fork-bc --seed-list $$seed --cpus-per-trial 1 --max-concurrent 1 \
			--reuse reports $(BASELINE_REUSE) \
			--out $(SEQUENTIAL_RUNS)/baseline/s$$seed || exit $$?; \
	done

ABLATION_EXTRA ?=

# make ablation-STUDY runs that study (`python -m ablations list` names them): a built-in one
# or a study file committed as studies/STUDY.toml; an unknown name gets the CLI's one-line
# error. Not in .PHONY: make skips pattern rules for those.
ablation-%: venv
	$(PY) -m ablations run $* $(ABLATION_ARGS) $(ABLATION_EXTRA)

# The components study at the smoke budget, then its report. The report is still made when
# a trial errored (exit 1: the tables hold what finished) and the target then fails; not
# after bad input (2) or an interruption (130).
ablation-smoke: venv
	@status=0; \
	$(PY) -m ablations run components --budget smoke $(if $(SEEDS),--seeds $(SEEDS)) \
		$(if $(ENVS),--envs $(ENVS)) --out $(RESULTS) $(ABLATION_EXTRA) \
		|| status=$$?; \
	if [ $$status -le 1 ]; then \
		$(PY) -m analysis report $(RESULTS)/components --out reports/smoke --pipeline-check \
			$(REPORT_ARGS) || exit $$?; \
	fi; \
	exit $$status
