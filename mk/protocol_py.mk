# proto-py: the Python side of the wire contract (issue 2).
#   make bench-protocol-py   streaming decode at 8/64/4096-byte reads and batch decode of an
#                            8-byte-read log against pymavlink on a recorded emulator stand run
#                            (interleaved rounds, median and spread), wire sizes (also in `make bench`)
#   make check-protocol-py   messages.py and protocol/vectors/*.json up to date (run by
#                            check-generated; the tests check the same)
BENCHES += bench-protocol-py
GENERATED += host/rotorlink/protocol/messages.py protocol/vectors/messages.json \
             protocol/vectors/hostile.json protocol/vectors/sequence.json

.PHONY: bench-protocol-py check-protocol-py
bench-protocol-py: bootstrap sim-lib
	@$(PY) tests/bench/bench_protocol.py $(BENCH_PROTOCOL_ARGS)

check-protocol-py: bootstrap
	@$(PY) -m rotorlink.protocol.codegen --check
	@$(PY) protocol/make_vectors.py --check

check-generated: check-protocol-py

# The streaming decoder's optional C helper (host/rotorlink/protocol/_fastdecode.c),
# a CPython extension built in place beside codec.py for the venv's Python; the
# codec falls back to its pure-Python paths when it is missing. Built before the
# tests (which run both paths) and the benchmark.
#   make proto-ext
PROTO_EXT_SRC := host/rotorlink/protocol/_fastdecode.c
.PHONY: proto-ext
proto-ext: bootstrap
	$(call py_ext,$(PROTO_EXT_SRC),host/rotorlink/protocol/_fastdecode)
bench-protocol-py test-py: proto-ext
