# CTMap: `make demo` runs the quick reproduction on the default area; `make test` runs the tests.
# Both set everything up on a fresh machine first (scripts/setup.sh, idempotent).
.PHONY: setup demo test test-slow bench

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/ctmap reproduce --quick --out out/demo

test:
	@CTMAP_WITH_BROWSER=1 bash scripts/setup.sh
	.venv/bin/python -m pytest -q -ra

test-slow: setup
	.venv/bin/python -m pytest -q -m slow

bench: setup
	.venv/bin/python benchmarks/routing.py
