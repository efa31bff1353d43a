# sim: the board emulator's shared library (issue 4).
#
# The firmware core, the real drivers and the host port, plus the emulator's
# device models (sim/models) and engine/physics (sim/engine), built with the
# host compiler at -O3 with link-time optimisation into one shared library that sim/lib.py loads with
# ctypes. -fvisibility=hidden: only the SIM_API symbols of
# sim/engine/sim_api.h are exported, so no firmware name binds to libc's.

SIM_BUILD     := $(BUILD)/sim
SIM_LIB       := $(SIM_BUILD)/librotorlink_sim.so
SIM_C_SRCS    := $(wildcard $(ROOT)/sim/engine/*.c $(ROOT)/sim/models/*.c)
SIM_C_HDRS    := $(wildcard $(ROOT)/sim/engine/*.h $(ROOT)/sim/models/*.h)
SIM_FW_SRCS   := $(wildcard $(ROOT)/board/core/*.c $(ROOT)/board/drivers/*.c $(ROOT)/board/port/host/*.c)
SIM_FW_HDRS   := $(wildcard $(ROOT)/board/core/*.h $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h \
                   $(ROOT)/board/port/host/*.h)
# Optimised and warnings as errors like every other build, including the
# optimiser's flow-based -Wmaybe-uninitialized. -O3 -flto (issue 15): one
# link of the firmware, host port and models, so the many small cross-file
# calls of a pass (ring_get, hal_*, hp_*) inline; measured on the still rig's
# C run loop, same bytes: -O2 493-506x, -O3 513-555x, -O2 -flto 590-639x,
# -O3 -flto 727-731x per CPU s (load 7 on 2 cores). No frame pointer: the
# library is profiled with perf's default sampling, which needs none. Float
# results cannot change: no -ffast-math, and -std=c11 keeps GCC's
# -ffp-contract=off (no fused multiply-add), so each seed's bytes are the
# same (tests/sim/test_determinism_golden.py).
# -fno-math-errno: the library never reads errno, so lrint (7 per IMU
# sample) becomes one cvtsd2si instead of a libm call and sqrt loses its
# errno branch; the values are the same IEEE results (still rig C loop
# 1004x -> 1024x, coaxial 845x -> 885x per CPU s at load 1.1, same bytes).
SIM_CFLAGS    := $(filter-out -O1 -g -fno-omit-frame-pointer,$(HOST_CFLAGS)) -O3 -flto=auto -fPIC \
                 -fno-math-errno -fvisibility=hidden -DCFG_PLATFORM=1
SIM_INCLUDES  := $(C_INCLUDES) -I$(ROOT)/sim/engine -I$(ROOT)/sim/models

.PHONY: sim-lib bench-sim
sim-lib: $(SIM_LIB)

$(SIM_LIB): $(SIM_C_SRCS) $(SIM_FW_SRCS) $(SIM_C_HDRS) $(SIM_FW_HDRS) $(ROOT)/mk/sim.mk
	@mkdir -p $(SIM_BUILD)
	$(HOST_CC) $(SIM_CFLAGS) $(SIM_INCLUDES) -shared -o $@.tmp $(filter %.c,$^) -lz -lm
	@mv -f $@.tmp $@

# Device models under ASan+UBSan, driven through the real drivers.
$(BUILD)/test_sim_models: $(ROOT)/tests/sim/test_sim_models.c $(SIM_C_SRCS) $(SIM_FW_SRCS) \
		$(SIM_C_HDRS) $(SIM_FW_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(SIM_INCLUDES) -DCFG_PLATFORM=1 -o $@ $(filter %.c,$^) -lz -lm

ifneq ($(wildcard $(ROOT)/tests/sim/test_sim_models.c),)
C_TESTS += $(BUILD)/test_sim_models
endif

bench-sim: bootstrap $(SIM_LIB)
	@$(PY) tests/bench/bench_sim.py

ifneq ($(wildcard $(ROOT)/tests/bench/bench_sim.py),)
BENCHES += bench-sim
endif
