# STM32F405 image (board/port/stm32f405 + board/core + board/drivers), the
# port self-test image, the pin-map check and the image size report.
#
#   make firmware      build/fw/rotorlink.{elf,bin,hex,map} and the size report
#   make fw-selftest   build/fw/selftest.elf: the port alone, for tests/qemu
#   make check-pins    hardware/gen_pins.py --check (also run by check-generated)

ARM_CC      ?= arm-none-eabi-gcc
ARM_OBJCOPY ?= arm-none-eabi-objcopy
FW_DIR      := $(BUILD)/fw
FW_PORT     := board/port/stm32f405
# One version for the image header (header.c) and HELLO (board/core/core_cfg.h).
FW_MAJOR    := 0
FW_MINOR    := 1
FW_PATCH    := 0
FW_VERSION  := -DCFG_FW_MAJOR=$(FW_MAJOR) -DCFG_FW_MINOR=$(FW_MINOR) -DCFG_FW_PATCH=$(FW_PATCH) \
               -DCFG_FW_VERSION_MAJOR=$(FW_MAJOR) -DCFG_FW_VERSION_MINOR=$(FW_MINOR) \
               -DCFG_FW_VERSION_PATCH=$(FW_PATCH)
FW_BUDGET   := --flash-budget 49152 --ram-budget 24576

ARM_ARCH    := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
ARM_CFLAGS  := -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
               $(ARM_ARCH) -Os -g -ffunction-sections -fdata-sections -fno-common \
               -ffreestanding -MMD -MP $(FW_VERSION)
ARM_INC     := -Iboard/hal -Iboard/core -Iboard/drivers -I$(FW_PORT)
ARM_LDFLAGS := $(ARM_ARCH) --specs=nano.specs -nostartfiles -Wl,--gc-sections \
               -Wl,-T,$(FW_PORT)/link.ld -Wl,--no-warn-rwx-segments

FW_PORT_SRCS := $(filter-out $(FW_PORT)/selftest.c $(FW_PORT)/main.c,$(wildcard $(FW_PORT)/*.c))
FW_APP_SRCS  := $(sort $(wildcard board/core/*.c board/drivers/*.c))
FW_PORT_OBJS := $(patsubst %.c,$(FW_DIR)/obj/%.o,$(FW_PORT_SRCS) $(FW_PORT)/main.c)
FW_COMMON_OBJS := $(patsubst %.c,$(FW_DIR)/obj/%.o,$(FW_PORT_SRCS))
FW_APP_OBJS  := $(patsubst %.c,$(FW_DIR)/obj/%.o,$(FW_APP_SRCS))
FW_ST_OBJS   := $(FW_COMMON_OBJS) $(FW_DIR)/obj/$(FW_PORT)/selftest.o

FW_ELF      := $(FW_DIR)/rotorlink.elf
FW_ST_ELF   := $(FW_DIR)/selftest.elf
FW_SIZE     := python3 $(FW_PORT)/size_report.py

.PHONY: firmware fw-selftest firmware-check check-pins bench-fw-size fw-force

# Objects rebuild when the flags change (a version bump, a CFG_ define).
FW_FLAGS_STAMP := $(FW_DIR)/cflags.stamp
$(FW_FLAGS_STAMP): fw-force
	@mkdir -p $(FW_DIR)
	@echo '$(ARM_CFLAGS) $(ARM_INC)' | cmp -s - $@ || echo '$(ARM_CFLAGS) $(ARM_INC)' > $@

$(FW_DIR)/obj/%.o: %.c $(FW_FLAGS_STAMP)
	@mkdir -p $(dir $@)
	@echo "  ARM-CC  $<"
	@$(ARM_CC) $(ARM_CFLAGS) $(ARM_INC) -c $< -o $@

-include $(FW_PORT_OBJS:.o=.d) $(FW_APP_OBJS:.o=.d) $(FW_DIR)/obj/$(FW_PORT)/selftest.d

$(FW_ELF): $(FW_PORT_OBJS) $(FW_APP_OBJS) $(FW_PORT)/link.ld
	@test -n "$(FW_APP_SRCS)" || { echo "firmware: no board/core or board/drivers sources yet"; exit 1; }
	@echo "  ARM-LD  $@"
	@$(ARM_CC) $(ARM_LDFLAGS) -Wl,-Map,$(FW_DIR)/rotorlink.map $(FW_PORT_OBJS) $(FW_APP_OBJS) -lm -o $@
	@if [ -f host/rotorlink/flash/image.py ]; then \
	    $(PY) -m rotorlink.flash.image stamp $@ || { rm -f $@; exit 1; }; \
	else echo "firmware: rotorlink.flash.image not there yet: image left unstamped"; fi

$(FW_DIR)/rotorlink.bin: $(FW_ELF)
	@$(ARM_OBJCOPY) -O binary --gap-fill 0xff $< $@

$(FW_DIR)/rotorlink.hex: $(FW_ELF)
	@$(ARM_OBJCOPY) -O ihex $< $@

$(FW_ST_ELF): $(FW_ST_OBJS) $(FW_PORT)/link.ld
	@echo "  ARM-LD  $@"
	@$(ARM_CC) $(ARM_LDFLAGS) -Wl,-Map,$(FW_DIR)/selftest.map $(FW_ST_OBJS) -o $@

firmware: $(FW_ELF) $(FW_DIR)/rotorlink.bin $(FW_DIR)/rotorlink.hex
	@$(FW_SIZE) $(FW_BUDGET) $(FW_ELF)

fw-selftest: $(FW_ST_ELF)

# `make test` builds the image and fails if it is over its budget.
firmware-check: firmware
	@$(FW_SIZE) $(FW_BUDGET) --check $(FW_ELF) >/dev/null

check-pins:
	@python3 hardware/gen_pins.py --check

check-generated: check-pins

bench-fw-size: firmware
	@$(FW_SIZE) $(FW_BUDGET) --bench $(FW_ELF)

TEST_TARGETS += firmware-check
BENCHES      += bench-fw-size
