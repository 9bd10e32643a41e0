# The two commands of the README. Each does all set-up it needs on a fresh Debian machine.
.PHONY: run test bench load cluster cluster-up

PORT ?= 8000
HOST ?= 127.0.0.1
DATA ?= data

run:
	@scripts/setup.sh run
	.venv/bin/voxcast serve --host $(HOST) --port $(PORT) --data $(DATA)

test:
	@scripts/setup.sh test
	.venv/bin/python -m pytest $(PYTEST_ARGS)

bench:  # speed vs error (docs/accuracy.md); add BENCH_ARGS="--peer cpu,gpu" after `pip install -e '.[peer]'`
	@scripts/setup.sh test
	@.venv/bin/pip install -q -e ".[bench]"
	.venv/bin/voxcast-bench $(BENCH_ARGS)

load:  # concurrent-load benchmark against a service it starts (README, Operations)
	@scripts/setup.sh run
	.venv/bin/voxcast-load $(LOAD_ARGS)

cluster:  # the local-cluster proof: SeaweedFS + 3 replicas + HAProxy on loopback, its report printed (README, Deploy)
	@scripts/setup.sh test
	.venv/bin/python -m pytest -s -q -p no:cacheprovider tests/cluster/test_cluster.py

cluster-up:  # the same cluster for a person to use: prints the balancer's address, Ctrl-C stops it all
	@scripts/setup.sh test
	.venv/bin/python -m tests.cluster.local
