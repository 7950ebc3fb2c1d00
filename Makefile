# The two commands of the README: `make demo` and `make test`. Both create .venv and install into it
# the exact versions of the committed lock, constraints.txt (pyproject.toml keeps the supported
# ranges). `make lock` refreshes the lock from the newest releases; `make test-latest` runs every
# test on the newest releases without touching the lock, the check that the ranges still hold.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    := out/demo
TK     := $(BIN)/toolkit
LOCK   := constraints.txt
# uv (from the lock, installed by the venv's pip) installs the lock: the same wheels as pip, in
# seconds rather than a minute, and their bytecode as pip compiles it (every command and node the
# tests start would compile its imports again without it). The build runs in the venv (setuptools
# and wheel from the lock), so nothing unlocked is installed.
UV      = $(BIN)/uv pip install --quiet --compile-bytecode --python $(BIN)/python -c $(LOCK)
INSTALL = $(UV) --no-build-isolation
EXTRAS := test,mutate,fuzz

.PHONY: demo test test-fast test-latest lint bench sample-data figures clean mutate fuzz lock

# The venv with the lock's uv, pip, setuptools and wheel; made again when the lock changes.
$(VENV)/.locked: $(LOCK)
	@$(PYTHON) -c 'import ensurepip, venv' 2>/dev/null || { \
	  echo "$(PYTHON) cannot create a virtualenv: install it with 'apt-get install python3-venv'"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c $(LOCK) uv
	$(UV) pip setuptools wheel
	touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.locked
	$(INSTALL) -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml $(VENV)/.locked
	$(INSTALL) -e '.[test]'
	touch $(VENV)/.installed $@

$(VENV)/.installed-mutate: pyproject.toml $(VENV)/.locked
	$(INSTALL) -e '.[test,mutate]'
	touch $(VENV)/.installed $(VENV)/.installed-test $@

$(VENV)/.installed-fuzz: pyproject.toml $(VENV)/.locked
	$(INSTALL) -e '.[test,fuzz]'
	touch $(VENV)/.installed $(VENV)/.installed-test $@

# The lock: every package (uv, pip, setuptools and wheel too) that the newest releases within
# pyproject.toml's ranges give for all extras, in a throwaway venv. Commit constraints.txt with the
# byte-level files regenerated from it (`make sample-data`, `python fuzz/make_seeds.py`).
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip setuptools wheel uv
	.venv-lock/bin/python -m pip install --quiet --disable-pip-version-check -e '.[$(EXTRAS)]'
	{ echo "# The lock: exact versions that make demo and make test install (pip install -c)."; \
	  echo "# Made by 'make lock' from the newest releases within pyproject.toml's ranges; do not edit."; \
	  .venv-lock/bin/python -m pip freeze --all --exclude-editable | LC_ALL=C sort -f; } > $(LOCK).part
	mv $(LOCK).part $(LOCK)
	rm -rf .venv-lock

# Every test on the newest releases (no lock), in a venv of its own: what a fresh clone would get
# if the lock were refreshed today.
test-latest:
	rm -rf .venv-latest
	$(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip setuptools wheel
	.venv-latest/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	.venv-latest/bin/python -m pip freeze --exclude-editable | grep -iE '^(numpy|pandas|pyarrow|scipy|cvxpy|clarabel)=='
	.venv-latest/bin/python -m pytest -q -n $(JOBS) --dist loadgroup

# The paper's Table 2 (sample_data/paper_table2.csv) at the paper's settings, certified on the paper
# grid with raw extremes (as its Fig. 7b).
TABLE2 := --nodes sample_data/paper_table2.csv --alpha 0.5 --range 128 --deadzone 4 --statistics raw --pulse-period 0.1

# The whole pipeline on the committed sample campaigns (sample_data/), outputs under out/demo/.
demo: $(VENV)/.installed
	@mkdir -p $(OUT)
	$(TK) ingest sample_data/paper_campaign.parquet sample_data/fine_campaign.parquet --out $(OUT)/response_rect.parquet > $(OUT)/ingest_rect.txt
	$(TK) ingest sample_data/paper_campaign.parquet --out $(OUT)/response_paper.parquet > $(OUT)/ingest_paper.txt
	$(TK) design $(OUT)/response_paper.parquet $(TABLE2) --out $(OUT)/paper_table2.json --plot $(OUT)/paper_table2.png | tee $(OUT)/paper_table2.txt
	$(TK) campaign sample_data/paper_campaign.parquet sample_data/fine_campaign.parquet --alpha 0.5 --range 128 --rig paper --out $(OUT)/campaign | tee $(OUT)/campaign.txt
	$(TK) export $(OUT)/campaign/certified.json --target c --out $(OUT)/export/c --force
	$(TK) export $(OUT)/campaign/certified.json --target python --out $(OUT)/export/python --force
	$(TK) export $(OUT)/campaign/certified.json --target ros1 --counts-per-rev 1024000 --out $(OUT)/export/ros1 --force
	$(TK) export $(OUT)/campaign/certified.json --target ros2 --counts-per-rev 1024000 --out $(OUT)/export/ros2 --force
	$(TK) verify $(OUT)/campaign/certified.json --rig paper --runtime python,c,ros1 --episodes 1000 --seed 1 --export $(OUT)/export/python --export $(OUT)/export/c --export $(OUT)/export/ros1 --report $(OUT)/report --force
	@mkdir -p $(OUT)/paper_design
	$(TK) design $(OUT)/response_paper.parquet --durations 0.001,0.003,0.005,0.009 --alpha 0.5 --range 128 --out $(OUT)/paper_design/controller.json | tee $(OUT)/paper_design.txt
	$(TK) plan $(OUT)/paper_design/controller.json --validate --out $(OUT)/paper_design/validation_plan.parquet > /dev/null
	$(TK) simulate --rig paper --plan $(OUT)/paper_design/validation_plan.parquet --seed 3 --out $(OUT)/paper_design/validation.parquet > /dev/null
	$(TK) certify $(OUT)/paper_design/controller.json $(OUT)/paper_design/validation.parquet --out $(OUT)/paper_design/certified.json | tee -a $(OUT)/paper_design.txt
	$(TK) compare $(OUT)/campaign/certified.json $(OUT)/paper_design/certified.json $(OUT)/paper_table2.json --names computed,paper-data,paper-table-2 --rig paper --episodes 1000 --seed 1 | tee $(OUT)/comparison.md
	@echo
	@echo "demo outputs in $(OUT)/:"
	@echo "  response_rect.parquet  statistics per pulse shape of the sample campaigns ($(OUT)/ingest_rect.txt)"
	@echo "  paper_table2.json      the paper's Table 2 as a controller table, its certificate on the paper grid"
	@echo "  campaign/              every round: plans, experiments, responses, controllers, certificates"
	@echo "  campaign/certified.json  the table whose out-of-sample certificate equals its design"
	@echo "  export/                the C, Python, ROS 1 and ROS 2 runtimes of certified.json"
	@echo "  report/index.html      closed-loop verification of every runtime against the guarantee"
	@echo "  paper_design/          the design restricted to the paper's data (its grid, four durations, no blends), certified"
	@echo "  comparison.md          computed design, paper-data design, the paper's Table 2 and the PID on the same episodes"

# pytest-xdist: a worker per core and two more, since the ROS tests' worker and the runner tests
# mostly wait on real time (on 2 cores: 252 s with 4 workers, 278 s with 3; JOBS=1 runs them one
# after another); --dist loadgroup keeps the ROS tests (marked ros) in
# one worker, and the tests of a module-scoped fixture in one. [done/total] ends each line. The
# tests and every command they start keep their bytecode (__pycache__/, ignored by git) even where
# PYTHONDONTWRITEBYTECODE is set: each worker and each command would compile them again.
JOBS ?= $(shell echo $$(( $$(nproc 2>/dev/null || echo 1) + 2 )))
PYTEST = env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m pytest -q -n $(JOBS) --dist loadgroup

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(PYTEST)

# The inner loop: no ROS, no cross compilers or clang, none of the slow end-to-end runs.
test-fast: $(VENV)/.installed-test
	$(PYTEST) -m 'not ros and not cross and not slow'

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(VENV)/.installed-test
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# Mutation testing (mutmut) of the modules that carry the guarantee, each against its own tests,
# time-boxed: MUTATE_SECONDS per module (default 180 s, about 21 minutes for all seven on 2 cores).
# Prints the surviving mutants, a summary line per module and overall, and a final JSON line.
# MUTATE_MODULES picks some (condition controller statistics experiments certify episodes bags);
# MUTATE_ARGS passes more (--resume, --jobs N). Not part of `make test`. See docs/mutants.md.
MUTATE_SECONDS ?= 180
MUTATE_MODULES ?=
MUTATE_ARGS ?=
mutate: $(VENV)/.installed-mutate
	$(BIN)/python tools/mutate.py --seconds $(MUTATE_SECONDS) $(MUTATE_ARGS) $(MUTATE_MODULES)

# Coverage-guided fuzzing (atheris, and libFuzzer with ASan/UBSan through clang) of the artefact
# readers and the C runtime, time-boxed: FUZZ_SECONDS per target (default 60 s, five targets).
# Prints per target the executions, the coverage and the findings (saved under fuzz/findings/);
# FUZZ_TARGETS picks some (experiments response plan controller pulse). Not part of `make test`,
# which replays the committed corpora (tests/test_fuzz.py). See fuzz/README.md.
FUZZ_SECONDS ?= 60
FUZZ_TARGETS ?=
fuzz: $(VENV)/.installed-fuzz
	$(BIN)/python fuzz/run.py --seconds $(FUZZ_SECONDS) $(FUZZ_TARGETS)

# The committed sample campaigns, regenerated byte for byte from the bundled paper rig.
sample-data: $(VENV)/.installed
	$(TK) simulate --rig paper --grid paper --reps 10 --seed 1 --trajectories --out sample_data/paper_campaign.parquet
	$(TK) simulate --rig paper --grid fine --reps 10 --seed 2 --trajectories --out sample_data/fine_campaign.parquet
	@mkdir -p $(OUT)
	$(TK) ingest sample_data/paper_campaign.parquet --out $(OUT)/response_paper.parquet > /dev/null
	$(TK) design $(OUT)/response_paper.parquet $(TABLE2) --out sample_data/paper_table2.json

# The README's figures, from the sample campaigns through the notebook's library calls.
figures: $(VENV)/.installed
	$(BIN)/python docs/figures/make_figures.py

clean:
	rm -rf $(VENV) .venv-lock .venv-latest out .pytest_cache .ruff_cache
