# The two commands of the README. Each sets up what is missing (scripts/setup.sh), then runs.
.PHONY: setup demo test bench clean

export MUJOCO_GL ?= egl
PY := .venv/bin/python

setup:
	@bash scripts/setup.sh

## the main job on the twin: record, convert, learn, self-evaluate, evaluate, coach, replay (README: make demo)
demo: setup
	.venv/bin/oneshot demo --out out/demo --overwrite

## the test suite
test: setup
	$(PY) -m pytest -q

## performance benchmarks (not tests): each prints its figures beside the peer or the limit
bench: setup
	$(PY) benchmarks/twin_speed.py

clean:
	rm -rf out .pytest_cache
