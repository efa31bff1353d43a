# fw-drivers: board/drivers (sensor and actuator drivers) and board/port/host
# (hal.h on virtual peripherals), with their host unit tests under ASan+UBSan.
#
# Every test links the real drivers and the real host port: the tests play
# the chips through the host port's API (bytes into rings, edges, SPI and
# GPIO callbacks), never by mocking driver internals.

DRV_SRCS  := $(wildcard $(ROOT)/board/drivers/*.c)
DRV_HP    := $(ROOT)/board/port/host/host_port.c
DRV_HDRS  := $(wildcard $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h $(ROOT)/board/port/host/*.h) \
             $(ROOT)/tests/c/test_drv_util.h
DRV_TESTS := $(patsubst $(ROOT)/tests/c/%.c,$(BUILD)/%,$(wildcard $(ROOT)/tests/c/test_drv_*.c \
             $(ROOT)/tests/c/test_host_port.c))

$(BUILD)/test_drv_% : $(ROOT)/tests/c/test_drv_%.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) -I$(ROOT)/tests/c -o $@ \
		$< $(DRV_SRCS) $(DRV_HP) -lm

$(BUILD)/test_host_port : $(ROOT)/tests/c/test_host_port.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) -I$(ROOT)/tests/c -o $@ \
		$< $(DRV_SRCS) $(DRV_HP) -lm

C_TESTS += $(DRV_TESTS)

.PHONY: test-drivers
test-drivers: $(DRV_TESTS)
	@set -e; for t in $(DRV_TESTS); do echo "== $$t"; $$t; done

# ---- benchmark (make bench) --------------------------------------------------
# Driver work per second of full sensor traffic under callgrind, per driver,
# and its share of a 168 MHz Cortex-M4 (tests/bench/bench_drv.py).
DRV_BENCH_CFLAGS := $(filter-out -O1,$(HOST_CFLAGS)) -O2

$(BUILD)/bench_drv: $(ROOT)/tests/bench/bench_drv.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(DRV_BENCH_CFLAGS) $(C_INCLUDES) -o $@ $< $(DRV_SRCS) $(DRV_HP) -lm

.PHONY: bench-drivers
bench-drivers: $(BUILD)/bench_drv
	@$(PY) $(ROOT)/tests/bench/bench_drv.py $(BUILD) 1

BENCHES += bench-drivers
