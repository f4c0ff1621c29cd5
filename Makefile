# The two quick-start commands: `make demo` and `make test`.
# Each creates .venv (Python 3.11+) and installs the project from pyproject.toml itself.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out
PYTEST_ARGS ?=

.PHONY: demo test test-stress bench lint clean venv browser

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/gcs-planner demo --out $(OUT)

# The operator page's end-to-end tests drive Debian's headless Chromium through its chromedriver.
browser:
	@(command -v chromium >/dev/null && command -v chromedriver >/dev/null) || \
	  (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver)

test: $(STAMP) browser
	$(VENV)/bin/ruff check gcs_planner sim tests bench
	$(PY) -m pytest -n 2 --timeout 600 $(PYTEST_ARGS)

# The integration and simulator tests while 4 busy processes of the run's own load the machine
# (tests/stress.py); they must pass as they do on a quiet machine.
test-stress: $(STAMP) browser
	$(PY) -m pytest -n 2 --timeout 900 --stress $(PYTEST_ARGS)

bench: $(STAMP) browser
	$(PY) bench/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check gcs_planner sim tests bench

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis build *.egg-info
