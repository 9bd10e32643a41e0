# The two commands of the README. Each does all set-up it needs on a fresh Debian machine.
.PHONY: run test lint bench

PORT ?= 8000
HOST ?= 127.0.0.1
DATA ?= data

run:
	@scripts/setup.sh run
	.venv/bin/voxcast serve --host $(HOST) --port $(PORT) --data $(DATA)

test:
	@scripts/setup.sh test
	.venv/bin/python -m pytest $(PYTEST_ARGS)

bench:
	@scripts/setup.sh test
	.venv/bin/voxcast bench $(BENCH_ARGS)
