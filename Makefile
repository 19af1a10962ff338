# The pipeline as file targets: each stage of each specimen is one folder
# outputs/<specimen>/<NN_stage>/ whose manifest.json is written last, so make
# re-runs a stage only when its inputs, the specimen settings or the code
# changed. `make all` runs every stage for every specimen; `make test` the tests.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-from-pyproject

SPECIMENS      := $(patsubst raw_ct/%/specimen.toml,%,$(wildcard raw_ct/*/specimen.toml))
MESH_SPECIMENS := $(foreach s,$(SPECIMENS),$(if $(wildcard raw_ct/$(s)/*.stl),$(s)))
CODE           := $(wildcard pipeline/*.py) $(STAMP)

.PHONY: all test ingest benchmark clean help
.DELETE_ON_ERROR:
.SECONDEXPANSION:

all: ingest

help:
	@echo "make all        run every stage for every specimen under raw_ct/"
	@echo "make test       run the tests"
	@echo "make ingest     stage 01 for every specimen"
	@echo "make benchmark  speed ratios against the bare libraries (minutes)"
	@echo "specimens: $(SPECIMENS)"

# The virtual environment, (re)built when missing or older than pyproject.toml.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $@

# --- stage 01 ingest -------------------------------------------------------
ingest: $(foreach s,$(MESH_SPECIMENS),outputs/$(s)/01_ingest/manifest.json)

outputs/%/01_ingest/manifest.json: $(CODE) raw_ct/%/specimen.toml $$(wildcard raw_ct/$$*/*.stl)
	$(PY) -m pipeline ingest --specimen raw_ct/$*

# --- checks ----------------------------------------------------------------
test: $(STAMP)
	$(PY) -m pytest

benchmark: $(STAMP)
	for script in benchmarks/bench_*.py; do $(PY) $$script || exit 1; done

clean:
	rm -rf outputs
