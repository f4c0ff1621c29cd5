# The two quick-start commands: `make demo` and `make test`.
# Each creates .venv (Python 3.11+) and installs the project from pyproject.toml itself.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out
PYTEST_ARGS ?=

.PHONY: demo test test-stress fuzz bench lint clean venv browser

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

# --timeout is a hang guard, not a deadline: on a machine loaded ~20 on 2 cores the demo fixture
# (both scenarios, figures and a SITL flight) alone takes ~15 minutes of wall time.
test: $(STAMP) browser
	$(VENV)/bin/ruff check gcs_planner sim tests bench
	$(PY) -m pytest -n 2 --timeout 1800 $(PYTEST_ARGS)

# The integration and simulator tests while 4 busy processes of the run's own load the machine
# (tests/stress.py); they must pass as they do on a quiet machine.
test-stress: $(STAMP) browser
	$(PY) -m pytest -n 2 --timeout 1800 --stress $(PYTEST_ARGS)

# The fuzz suite at 50x its CI size (>= 100,000 cases per input surface); one JSON line per
# surface (cases / crashes / hangs / wrong / clean errors / accepted) goes to $(FUZZ_REPORT).
FUZZ_SCALE  ?= 50
FUZZ_REPORT ?= fuzz-report.jsonl
fuzz: $(STAMP)
	rm -f $(FUZZ_REPORT)
	GCS_FUZZ_SCALE=$(FUZZ_SCALE) GCS_FUZZ_REPORT=$(abspath $(FUZZ_REPORT)) $(PY) -m pytest -n 2 \
		--timeout 7200 -q tests/test_fuzz_inputs.py tests/test_fuzz_mavlink.py tests/test_fuzz_planner.py $(PYTEST_ARGS)

bench: $(STAMP) browser
	$(PY) bench/run_all.py

lint: $(STAMP)
	$(VENV)/bin/ruff check gcs_planner sim tests bench

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis build *.egg-info
