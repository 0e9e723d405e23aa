SHELL := /bin/bash
PY ?= .venv/bin/python

.PHONY: setup lint format type test test-slow ci demo

setup:
	bash scripts/setup.sh

lint:
	$(PY) -m ruff check .

format:
	$(PY) -m ruff check --fix .

type:
	$(PY) -m mypy sb3_erppo maritime_env

test:
	$(PY) -m pytest -n 2 -q

test-slow:
	$(PY) -m pytest -m slow -q

ci:
	bash .ci/run

demo:
	bash scripts/run_demo.sh
