# One-command setup: every target that needs Python builds .venv from nothing when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PYTEST_WORKERS ?= 2

.PHONY: demo demo-eval test bench venv clean-venv assets

venv: $(STAMP)

$(STAMP): pyproject.toml setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade -q pip
	$(PY) -m pip install -q torch==2.14.1 torchvision==0.29.1
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

# Demo split (assets/demo/README.md): gt.npz plus prediction files. Until gt.npz exists: gallery only.
DEMO ?= assets/demo
DEMO_OUT ?= reports/demo
DEMO_WORKERS ?= 2
GRASPEVAL := $(VENV)/bin/graspeval

demo: $(STAMP)
	$(VENV)/bin/uvmodel gallery --out reports/assets
	@if [ -f $(DEMO)/gt.npz ]; then $(MAKE) --no-print-directory demo-eval; \
	else echo "make demo: no $(DEMO)/gt.npz yet; evaluation skipped (gallery only)"; fi

# Evaluates the ground truth itself and every other schema-v1 file in $(DEMO) against gt.npz into
# $(DEMO_OUT)/<file stem>/, then compares them with the ground truth as baseline into $(DEMO_OUT)/compare/.
# The simulation runs when graspeval has it (evaluate records when it does not).
demo-eval: $(STAMP)
	rm -rf $(DEMO_OUT)
	set -e; runs="$(DEMO_OUT)/gt"; \
	$(GRASPEVAL) evaluate $(DEMO)/gt.npz --gt $(DEMO)/gt.npz --out $(DEMO_OUT)/gt --workers $(DEMO_WORKERS) --no-progress; \
	for p in $(DEMO)/*.npz; do \
	  n=$$(basename $$p .npz); [ "$$n" = gt ] && continue; \
	  if ! $(GRASPEVAL) validate $$p > /dev/null 2>&1; then echo "make demo: skipping $$p (not a schema v1 hand file)"; continue; fi; \
	  $(GRASPEVAL) evaluate $$p --gt $(DEMO)/gt.npz --out $(DEMO_OUT)/$$n --workers $(DEMO_WORKERS) --no-progress; \
	  runs="$$runs $(DEMO_OUT)/$$n"; \
	done; \
	$(GRASPEVAL) compare $$runs --baseline $(DEMO_OUT)/gt --out $(DEMO_OUT)/compare

test: $(STAMP)
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) tests

bench: $(STAMP)
	$(PY) -m pytest -q -p no:xdist tests/benchmarks -o python_files='bm_*.py' -s

# Rebuild the committed assets from the pinned PyPI wheels (needs the registry, not needed at run time).
assets: $(STAMP)
	$(PY) scripts/build_openhand.py
	$(PY) scripts/build_objects.py

clean-venv:
	rm -rf $(VENV)
