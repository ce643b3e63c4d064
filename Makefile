# formca — the commands: `make demo`, `make test` and `make lint`. Each builds .venv from
# requirements.lock (pinned) on first use, then runs.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.formca-installed
OUT    ?= out/demo

.PHONY: venv demo test lint bench clean

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -m formca warmup
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m formca.demo --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider

# ruff and mypy with the settings of pyproject.toml ([tool.ruff], [tool.mypy])
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

bench: $(STAMP)
	$(PY) bench/plan_bench.py
	$(PY) bench/controller_bench.py
	$(PY) bench/exec_bench.py
	$(PY) bench/level2_bench.py
	$(PY) bench/level2_breakdown.py
	$(PY) bench/avoidance_bench.py
	$(PY) bench/level2_scale_bench.py   # exits 1 on a danger entry, a collision or a missed goal
	$(PY) bench/sweep_bench.py

clean:
	rm -rf $(VENV) out build *.egg-info
