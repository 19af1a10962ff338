# The pipeline as file targets: each stage of each specimen is one folder
# outputs/<specimen>/<NN_stage>/ whose manifest.json is written last, so make
# re-runs a stage only when its inputs, the specimen settings or the code
# changed. `make all` runs every stage for every specimen; `make test` the tests.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv

# Two stages at a time (this machine's kind has 2 cores): the specimens are
# independent chains, so `make all` takes about as long as its longest chain
# (sample-ct and openear-alpha-ct) instead of the sum of all three. Each
# stage's output is shown whole when it ends (no progress bars then: its
# stderr is not a terminal); `make all JOBS=1 VERBOSE=1` runs one stage at a
# time, with the bars. The outputs are the same bytes either way.
JOBS ?= 2
MAKEFLAGS += --jobs=$(JOBS) --output-sync=target
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-from-lock
# Every runtime and test package at an exact version and hash (docs/install.md); `make lock` refreshes it.
LOCK       := requirements.lock
BENCH_LOCK := requirements-bench.lock
UV_VERSION := 0.13.15

# Each stage prints one line when it succeeds (what it wrote, its headline figure) and make
# does not echo the commands; `make all VERBOSE=1` echoes them and passes --verbose: each
# stage's details on stderr, and progress bars on a terminal (JOBS=1).
VERBOSE ?=
ifneq ($(filter 1 yes true,$(VERBOSE)),)
PIPELINE := $(PY) -m pipeline --verbose
Q :=
else
PIPELINE := $(PY) -m pipeline
Q := @
endif


stage    = $(foreach s,$(LONGEST_FIRST),outputs/$(s)/$(1)/manifest.json)

# What each specimen folder holds (bones found case-insensitively, generated
# specimens as their specimen.toml declares them) comes from the same code the
# stages use, run with the standard library only: pipeline/core/specimen_files.py.
# It also lists the code each stage reads, CODE_<stage>: the stage's module and
# everything it imports, transitively, with the seed's and the species' tables
# (pipeline.core.specimen_files.code_files), so no rule names a module by hand.
SPECIMEN_MK := outputs/.specimens.mk
$(SPECIMEN_MK): $(wildcard raw_ct/*/specimen.toml) $(wildcard raw_ct/*/) $(wildcard pipeline/*.py pipeline/*/*.py)
	@mkdir -p outputs
	@$(PYTHON) -m pipeline.core.specimen_files raw_ct > $@.tmp.$$$$ && mv $@.tmp.$$$$ $@ || { rm -f $@.tmp.$$$$; exit 2; }
include $(SPECIMEN_MK)

# The specimens with the longest chains first: make starts the runnable target it meets first in
# the goal's list, so on two cores a generated specimen (sample-ct, then a label map to ingest) starts
# at once and the short chains (meshes, then the seed's tables alone) fill the other core. In the order
# the folders sort (gp-seed first) the longest chain started only when gp-seed's ended: make all took
# 114 s against 96 s this way (docs/benchmarks.md).
GENERATED_SPECIMENS := $(foreach g,$(GENERATED),$(word 2,$(subst /, ,$(g))))
LONGEST_FIRST := $(filter $(GENERATED_SPECIMENS),$(MESH_SPECIMENS)) \
	$(filter-out $(GENERATED_SPECIMENS),$(MESH_SPECIMENS)) $(filter-out $(MESH_SPECIMENS),$(SPECIMENS))

.PHONY: all test test-slow test-all test-latest lint lock sample-ct ingest decimate repair layers inertia model check export benchmark benchmark-robustness benchmark-cohort fuzz mutants clean help uq cohort
.DELETE_ON_ERROR:
# A stage writes its folder under a temporary name and swaps it in, manifest.json included, so a
# manifest is never half-written; a kill or Ctrl-C just after the swap must not make make delete the
# new one (which would leave a folder the pipeline then refuses as foreign): every manifest, and every
# generator's record, is precious (by the rules' patterns and by name: a pattern alone covers only
# the rules written with it).
STAGE_DIRS := 01_ingest 02_decimate 03_repair 04_layers 05_inertia 06_model uq 07_check 08_export
.PRECIOUS: $(foreach st,$(STAGE_DIRS),outputs/%/$(st)/manifest.json) \
	$(foreach s,$(SPECIMENS),$(foreach st,$(STAGE_DIRS),outputs/$(s)/$(st)/manifest.json)) $(GENERATED)
.SECONDEXPANSION:

all: check export
	@$(PY) -m pipeline summary

help:
	@echo "make all        run every stage for every specimen under raw_ct/"
	@echo "make all VERBOSE=1   the same, with each stage's details (and the commands make runs)"
	@echo "make test       run the tests (without those marked slow); make test-slow: those; make test-all: every test"
	@echo "make lint       ruff check (pyflakes, pycodestyle, bugbear, the kernels' type hints) and ruff format --check; .ci/run runs it first"
	@echo "make lock       resolve requirements.lock anew (newest releases); make test-latest: the tests on them"
	@echo "make sample-ct  build the generated specimens (raw_ct/<name>/generated/)"
	@echo "make ingest | decimate | repair | layers | inertia | model | check   one stage (and those before it) for every specimen"
	@echo "make export    stage 08: chain.xml (MuJoCo), chain.mat, chain.npz, tables for every specimen"
	@echo "make check STRICT=1   also fail when a physical-validation row fails"
	@echo "make benchmark  speed ratios against the bare libraries, and the robustness benchmark (minutes)"
	@echo "make benchmark-robustness   openear-alpha degraded as real scans are: frame, umbo, side against the targets"
	@echo "make benchmark-cohort   8 specimens on a dask scheduler with 1, 2 and 4 workers: times and ratios (25 minutes)"
	@echo "make fuzz       3,200 seeded mutated inputs through the command line: every finding class must be 0"
	@echo "make mutants    the listed mutants of the code, each of which the tests must kill"
	@echo "make uq         the uncertainty stage outputs/<specimen>/uq/ for every specimen"
	@echo "make cohort     every stage of every specimen as Dask tasks on a dask scheduler and 2 workers (127.0.0.1), and the cohort table"
	@echo "specimens: $(SPECIMENS)"

# The virtual environment, built anew from the lock when missing or older than the lock or pyproject.toml:
# the locked packages by hash and without resolving (--no-deps: the lock is complete), then the project itself.
$(STAMP): pyproject.toml $(LOCK)
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	$(VENV)/bin/python -m pip install --quiet --no-deps -e .
	touch $@

# The lock, resolved anew by uv (pinned here) from pyproject.toml with today's newest releases, for CPython 3.11.
# Review the difference (git diff requirements.lock), run `make test`, and commit both files.
LOCK_VENV := .venv-lock
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet uv==$(UV_VERSION)
	$(LOCK_VENV)/bin/uv pip compile --quiet --upgrade --generate-hashes --python-version 3.11 \
		--extra test --custom-compile-command "make lock" -o $(LOCK) pyproject.toml
	$(LOCK_VENV)/bin/uv pip compile --quiet --upgrade --generate-hashes --python-version 3.11 \
		--extra test --extra bench --custom-compile-command "make lock" -o $(BENCH_LOCK) pyproject.toml
	rm -rf $(LOCK_VENV)

# The suite on a separate environment made from pyproject.toml alone, with the newest releases: a release that
# breaks the project shows here, not on a user's machine. It first lists the packages that differ from the lock.
LATEST_VENV := .venv-latest
test-latest:
	rm -rf $(LATEST_VENV)
	$(PYTHON) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade -e '.[test]'
	$(LATEST_VENV)/bin/python scripts/lock_diff.py $(LOCK)
	PIPELINE_UNLOCKED=1 $(LATEST_VENV)/bin/python -m pytest -n $(TEST_JOBS)

# --- generated specimens (their rules come from $(SPECIMEN_MK)) -------------
sample-ct: $(GENERATED)

# --- stage 01 ingest -------------------------------------------------------
ingest: $(call stage,01_ingest)

outputs/%/01_ingest/manifest.json: $(STAMP) $(CODE_ingest) raw_ct/%/specimen.toml $$(INPUTS_$$*)
	$(Q)$(PIPELINE) ingest --specimen raw_ct/$*

# --- stage 02 decimate -----------------------------------------------------
decimate: $(call stage,02_decimate)

outputs/%/02_decimate/manifest.json: $(STAMP) $(CODE_decimate) raw_ct/%/specimen.toml outputs/%/01_ingest/manifest.json
	$(Q)$(PIPELINE) decimate --specimen raw_ct/$*

# --- stage 03 repair -------------------------------------------------------
repair: $(call stage,03_repair)

outputs/%/03_repair/manifest.json: $(STAMP) $(CODE_repair) raw_ct/%/specimen.toml outputs/%/02_decimate/manifest.json
	$(Q)$(PIPELINE) repair --specimen raw_ct/$*

# --- stage 04 layers ------------------------------------------------------
layers: $(call stage,04_layers)

outputs/%/04_layers/manifest.json: $(STAMP) $(CODE_layers) raw_ct/%/specimen.toml outputs/%/03_repair/manifest.json
	$(Q)$(PIPELINE) layers --specimen raw_ct/$*

# --- stage 05 inertia (and the landmarks) ------------------------------------
# A hand-placed landmarks file in the specimen folder is used; without one the
# landmarks are placed by the rules of pipeline/anatomy/landmark_rules.py.
inertia: $(call stage,05_inertia)

outputs/%/05_inertia/manifest.json: $(STAMP) $(CODE_inertia) raw_ct/%/specimen.toml outputs/%/03_repair/manifest.json \
		outputs/%/04_layers/manifest.json $$(LANDMARKS_$$*)
	$(Q)$(PIPELINE) inertia --specimen raw_ct/$*

# --- stage 06 model ---------------------------------------------------------
# Specimens without meshes (gp-seed) start here, from the seed's tables. With [fit]
# in specimen.toml the stage also identifies parameters against the targets (fit/).
MODEL_ONLY := $(filter-out $(MESH_SPECIMENS),$(SPECIMENS))

model: $(foreach s,$(LONGEST_FIRST),outputs/$(s)/06_model/manifest.json)

$(foreach s,$(MESH_SPECIMENS),outputs/$(s)/06_model/manifest.json): outputs/%/06_model/manifest.json: \
		$(STAMP) $(CODE_model) raw_ct/%/specimen.toml outputs/%/05_inertia/manifest.json $$(FIT_$$*)
	$(Q)$(PIPELINE) model --specimen raw_ct/$*

$(foreach s,$(MODEL_ONLY),outputs/$(s)/06_model/manifest.json): outputs/%/06_model/manifest.json: \
		$(STAMP) $(CODE_model) raw_ct/%/specimen.toml $$(LANDMARKS_$$*) $$(FIT_$$*)
	$(Q)$(PIPELINE) model --specimen raw_ct/$*

# --- stage 07 check ---------------------------------------------------------
# Exits 1 when a numerical-consistency check fails; with STRICT=1 also when a
# physical-validation row fails (seed defects are reported, never failures).
# The report is kept when --strict fails (a check's failure is no broken output).
STRICT ?=
.PRECIOUS: outputs/%/07_check/manifest.json
check: $(foreach s,$(LONGEST_FIRST),outputs/$(s)/07_check/manifest.json)

outputs/%/07_check/manifest.json: $(STAMP) $(CODE_check) raw_ct/%/specimen.toml outputs/%/06_model/manifest.json \
		$$(if $$(filter $$*,$$(MESH_SPECIMENS)),outputs/$$*/03_repair/manifest.json outputs/$$*/05_inertia/manifest.json)
	$(Q)$(PIPELINE) check --specimen raw_ct/$* $(if $(filter 1 yes true,$(STRICT)),--strict)

# --- stage 08 export ---------------------------------------------------------
# chain.xml (MuJoCo, with the repaired bones of 03 turned by 05's frame.json as mesh assets, or
# inertia-equivalent ellipsoids for a specimen without meshes), chain.mat, chain.npz, the tables; reads
# 06's model_input.json and model.json, and for a specimen with meshes 03's bones and 05's frame.json and
# bodies.json (each stage folder's manifest.json is written last, so it stands for the folder).
export: $(foreach s,$(LONGEST_FIRST),outputs/$(s)/08_export/manifest.json)

outputs/%/08_export/manifest.json: $(STAMP) $(CODE_export) raw_ct/%/specimen.toml outputs/%/06_model/manifest.json \
		$$(if $$(filter $$*,$$(MESH_SPECIMENS)),outputs/$$*/03_repair/manifest.json outputs/$$*/05_inertia/manifest.json)
	$(Q)$(PIPELINE) export --specimen raw_ct/$*

# --- uq: uncertainty and sensitivity between stages 06 and 07 ------------------
# outputs/<specimen>/uq/ from the specimen's [uq] (default budget: pipeline/inference/uncertainty.py); stage 07
# shows its 95 % intervals, so the check of a specimen also waits for its uq folder.
uq: $(foreach s,$(LONGEST_FIRST),outputs/$(s)/uq/manifest.json)

outputs/%/uq/manifest.json: $(STAMP) $(CODE_uq) raw_ct/%/specimen.toml outputs/%/06_model/manifest.json \
		$$(if $$(filter $$*,$$(MESH_SPECIMENS)),outputs/$$*/05_inertia/manifest.json)
	$(Q)$(PIPELINE) uq --specimen raw_ct/$*

$(foreach s,$(SPECIMENS),outputs/$(s)/07_check/manifest.json): outputs/%/07_check/manifest.json: \
		outputs/%/uq/manifest.json

# --- cohort: every stage of every specimen as Dask tasks -------------------------
# A dask scheduler and COHORT_WORKERS workers of one thread started on 127.0.0.1 with the dask CLI
# (pipeline/cluster.py: free ports, this folder and this package for the workers, all of them stopped at
# the end, also on a failure or Ctrl-C), the cohort run through `--scheduler` on it; SCHEDULER=tcp://host:8786
# uses a running cluster instead (docs/uq.md). The outputs are the bytes the stages write one by one (make
# all), on any out-root (COHORT_ARGS="--out-root DIR"); the table goes to outputs/cohort/.
COHORT_WORKERS ?= 2
COHORT_ARGS ?=
SCHEDULER ?=
cohort: $(STAMP) $(GENERATED)
ifeq ($(SCHEDULER),)
	$(Q)$(PY) -m pipeline.cluster --workers $(COHORT_WORKERS) -- \
		$(PIPELINE) cohort $(addprefix raw_ct/,$(SPECIMENS)) --scheduler '{scheduler}' $(COHORT_ARGS)
else
	$(Q)$(PIPELINE) cohort $(addprefix raw_ct/,$(SPECIMENS)) --scheduler $(SCHEDULER) $(COHORT_ARGS)
endif

# --- tests and benchmarks --------------------------------------------------
# The tests on TEST_JOBS processes (pytest-xdist; every test writes only below its own tmp_path). `make test`
# leaves out the tests marked slow (whole-specimen runs and the sympy derivations, each 10 s or more: docs/testing.md);
# `make test-slow` runs only those, `make test-all` both; CI (.ci/run) runs both. TEST_JOBS=0: in this process.
TEST_JOBS ?= 2
test: $(STAMP)
	$(PY) -m pytest -n $(TEST_JOBS) -m "not slow"

test-slow: $(STAMP)
	$(PY) -m pytest -n $(TEST_JOBS) -m slow

# The style and bug gate of .ci/run ([tool.ruff] in pyproject.toml): pyflakes, pycodestyle, bugbear,
# and type hints on every function of pipeline/core, mesh and dynamics (docs/testing.md).
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test-all: $(STAMP)
	$(PY) -m pytest -n $(TEST_JOBS)

# Every benchmark runs, even after one fails (bench_robustness.py exits 1 while a target of issue 19
# is missed); make fails at the end if any did, naming them.
benchmark: $(STAMP)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r $(BENCH_LOCK)
	@failed=""; for script in $(filter-out $(COHORT_BENCH),$(wildcard benchmarks/bench_*.py)); do echo "== $$script"; $(PY) $$script || failed="$$failed $$script"; done; \
	if [ -n "$$failed" ]; then echo "benchmarks that failed:$$failed"; exit 1; fi

# A cohort of 8 specimens on a dask scheduler with 1, 2 and 4 workers (docs/benchmarks.md): about 25
# minutes on this 2-core machine, so not part of `make benchmark`. COHORT_BENCH_ARGS="--specimens 12 --workers 1 2 4 8".
COHORT_BENCH := benchmarks/bench_cohort_workers.py
COHORT_BENCH_ARGS ?=
benchmark-cohort: $(STAMP)
	$(PY) $(COHORT_BENCH) $(COHORT_BENCH_ARGS)

# The robustness benchmark alone (docs/robustness.md): openear-alpha degraded as real scans are, 60
# variants (ROBUSTNESS_ARGS=--quick: 20; --rows: one line per variant); exits 1 when a target fails.
ROBUSTNESS_ARGS ?=
benchmark-robustness: $(STAMP)
	$(PY) benchmarks/bench_robustness.py $(ROBUSTNESS_ARGS)

# 3,200 seeded mutated inputs through the command line in fourteen families, shared by weight (fuzz/campaign.py,
# docs/testing.md: the subprocess families, kills and concurrent runs among them, get fewer); exits 1 on any finding.
FUZZ_CASES ?= 3200
fuzz: $(STAMP)
	MPLBACKEND=Agg $(PY) fuzz/campaign.py --cases $(FUZZ_CASES)

# Each listed mutant of the code (mutants/run.py) must make a test fail; exits 1 when one survives.
mutants: $(STAMP)
	MPLBACKEND=Agg $(PY) mutants/run.py

clean:
	rm -rf outputs
