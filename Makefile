# rotorlink top-level build. `make demo` and `make test` work on a fresh
# Debian machine: both run tools/bootstrap.sh first (idempotent).
#
# Each part of the tree adds its own rules in mk/*.mk and appends to:
#   C_TESTS      host C unit-test binaries (built with ASan+UBSan, run by test-c)
#   GENERATED    generated files checked by check-generated
#   TEST_TARGETS further phony targets that test-c runs (fuzz smoke run, ...)
#   BENCHES      phony benchmark targets run by `make bench`
SHELL := /bin/bash
.DEFAULT_GOAL := help

ROOT    := $(abspath .)
BUILD   := $(ROOT)/build
VENV    := $(ROOT)/.venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.rotorlink-deps

HOST_CC      ?= gcc
HOST_CFLAGS  := -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
                -g -O1 -fno-omit-frame-pointer
SAN_FLAGS    := -fsanitize=address,undefined -fno-sanitize-recover=all
C_INCLUDES   := -I$(ROOT)/board/hal -I$(ROOT)/board/core -I$(ROOT)/board/drivers \
                -I$(ROOT)/board/port/host

# $(call py_ext,SOURCE,OUTPUT,EXTRA_CFLAGS): an optional CPython extension
# (OUTPUT without its suffix) built in place for the venv's Python when its
# source is newer; the package falls back to its Python code without it.
define py_ext
@inc=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["include"])') && \
suf=$$($(PY) -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))') && \
out=$(2)$$suf && \
if [ ! -e "$$out" ] || [ $(1) -nt "$$out" ]; then \
  $(HOST_CC) -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
    -O2 $(3) -fPIC -shared -I"$$inc" $(1) -o "$$out.tmp" -lm && mv "$$out.tmp" "$$out"; \
fi
endef

C_TESTS   :=
TEST_TARGETS :=
GENERATED :=
BENCHES   :=

.PHONY: help bootstrap demo test test-c test-py lint check-generated firmware bench fuzz clean

help:
	@echo "make demo     run a thrust-stand step test against the emulator"
	@echo "make test     run every test (C under ASan/UBSan, Python, QEMU)"
	@echo "make firmware build the STM32F405 image and print its size"
	@echo "make bench    run the benchmarks in tests/bench/"
	@echo "make fuzz     run the protocol fuzzer for longer"

bootstrap: $(STAMP)
$(STAMP): pyproject.toml tools/bootstrap.sh
	@bash tools/bootstrap.sh

include $(sort $(wildcard mk/*.mk))

check-generated: bootstrap
	@$(PY) protocol/gen.py --check

lint: bootstrap
	@$(VENV)/bin/ruff check host sim tests protocol tools hardware board

# The test binaries build two at a time (the machines have 2 cores); they run one by one.
test-c: bootstrap
	@$(MAKE) --no-print-directory -j2 $(C_TESTS)
	@set -e; for t in $(C_TESTS); do echo "== $$t"; $$t; done
	$(if $(strip $(TEST_TARGETS)),@$(MAKE) --no-print-directory $(TEST_TARGETS) </dev/null)

# Two pytest-xdist workers: a serial run spends most of its time waiting on
# emulators and subprocesses (about 45 % of one core on a quiet 2-core machine).
# Each test file stays on one worker (tests/conftest.py groups them).
test-py: bootstrap sim-lib
	@$(PY) -m pytest -q -n 2 --dist loadgroup tests

test: bootstrap check-generated test-c test-py lint

demo: bootstrap
	@$(PY) -m rotorlink.demo

# BENCHES holds phony targets, each printing its figures and ratios.
bench: bootstrap
	$(if $(strip $(BENCHES)),@$(MAKE) --no-print-directory $(BENCHES))

clean:
	rm -rf $(BUILD)
