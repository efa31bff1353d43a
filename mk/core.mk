# fw-core: the firmware's portable core (board/core, except proto_*).
#
# Host unit tests of the core: built with ASan+UBSan against the host port
# (board/port/host) and the real drivers, appended to C_TESTS.

CORE_SRCS     := $(filter-out $(ROOT)/board/core/proto_%,$(wildcard $(ROOT)/board/core/*.c))
CORE_PROTO    := $(ROOT)/board/core/proto_gen.c $(ROOT)/board/core/proto_frame.c
CORE_DRV_SRCS := $(wildcard $(ROOT)/board/drivers/*.c)
CORE_HP_SRCS  := $(wildcard $(ROOT)/board/port/host/*.c)
CORE_HDRS     := $(wildcard $(ROOT)/board/core/*.h $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h \
                   $(ROOT)/board/port/host/*.h) $(ROOT)/tests/c/test_core_util.h
# The host build reports platform HOST_EMULATOR in HELLO.
CORE_TEST_DEFS := -DCFG_PLATFORM=1
CORE_ALL_SRCS := $(CORE_SRCS) $(CORE_PROTO) $(CORE_DRV_SRCS) $(CORE_HP_SRCS)

# Pure state machines (arming, failsafe, scheduler, image check).
$(BUILD)/test_core_arm: $(ROOT)/tests/c/test_core_arm.c $(ROOT)/board/core/arm.c \
		$(ROOT)/board/core/tlm.c $(ROOT)/board/core/img.c $(CORE_PROTO) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

# Outputs: channel config, clamping, resolution onto the PWM driver and host port.
$(BUILD)/test_core_out: $(ROOT)/tests/c/test_core_out.c $(ROOT)/board/core/out.c \
		$(ROOT)/board/drivers/pwm.c $(ROOT)/board/drivers/drv_common.c $(CORE_HP_SRCS) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

# The whole firmware (core + drivers + host port) through its link.
$(BUILD)/test_core_app: $(ROOT)/tests/c/test_core_app.c $(CORE_ALL_SRCS) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

C_TESTS += $(BUILD)/test_core_arm $(BUILD)/test_core_out $(BUILD)/test_core_app

# ---- benchmarks (make bench) ------------------------------------------------
# Optimised for size like the STM32 image (-Os), no sanitizers.
CORE_BENCH_CFLAGS := $(filter-out -O1,$(HOST_CFLAGS)) -Os
CORE_BENCH_SRCS   := $(ROOT)/tests/bench/bench_board_models.c $(CORE_ALL_SRCS)

$(BUILD)/bench_board_latency: $(ROOT)/tests/bench/bench_board_latency.c $(CORE_BENCH_SRCS) \
		$(ROOT)/tests/bench/bench_board_models.h $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(CORE_BENCH_CFLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ $(filter %.c,$^) -lm

$(BUILD)/bench_board_loop: $(ROOT)/tests/bench/bench_board_loop.c $(CORE_BENCH_SRCS) \
		$(ROOT)/tests/bench/bench_board_models.h $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(CORE_BENCH_CFLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ $(filter %.c,$^) -lm

.PHONY: bench-board-latency bench-board-loop
bench-board-latency: $(BUILD)/bench_board_latency
	@$(BUILD)/bench_board_latency 2000

# Instructions inside app_poll per second of board time under callgrind, and
# their share of a 168 MHz Cortex-M4 (tests/bench/bench_board_loop.py).
bench-board-loop: $(BUILD)/bench_board_loop
	@$(PY) $(ROOT)/tests/bench/bench_board_loop.py $(BUILD) 2

BENCHES += bench-board-latency bench-board-loop

# ---- portability: the core compiles for the Cortex-M4 with only hal.h, the
# drivers' headers and proto_* on the include path (no port headers).
CORE_ARM_CC     ?= arm-none-eabi-gcc
CORE_ARM_CFLAGS := -std=c11 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os \
                   -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
                   -ffunction-sections -fdata-sections
.PHONY: test-core-arm-compile
test-core-arm-compile:
	@mkdir -p $(BUILD)/core-arm
	@set -e; for f in $(CORE_SRCS); do \
	    $(CORE_ARM_CC) $(CORE_ARM_CFLAGS) -I$(ROOT)/board/hal -I$(ROOT)/board/core \
	        -I$(ROOT)/board/drivers -c $$f -o $(BUILD)/core-arm/$$(basename $$f .c).o; done
	@arm-none-eabi-size -t $(BUILD)/core-arm/*.o | tail -1 | \
	    awk '{printf "test-core-arm-compile: board/core for Cortex-M4: text %d B, data %d B, bss %d B\n", $$1, $$2, $$3}'

TEST_TARGETS += test-core-arm-compile
