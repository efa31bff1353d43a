# proto-py: the Python protocol benchmarks (issue 2). Tests run through `pytest tests`.
BENCHES += bench-protocol-py

.PHONY: bench-protocol-py
bench-protocol-py: bootstrap
	@$(PY) tests/bench/bench_protocol.py
