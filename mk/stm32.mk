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
FW_VERSION  := -DCFG_FW_MAJOR=0 -DCFG_FW_MINOR=1 -DCFG_FW_PATCH=0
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

.PHONY: firmware fw-selftest firmware-check check-pins bench-fw-size

$(FW_DIR)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) $(ARM_INC) -c $< -o $@

-include $(FW_PORT_OBJS:.o=.d) $(FW_APP_OBJS:.o=.d) $(FW_DIR)/obj/$(FW_PORT)/selftest.d

$(FW_ELF): $(FW_PORT_OBJS) $(FW_APP_OBJS) $(FW_PORT)/link.ld
	@test -n "$(FW_APP_SRCS)" || { echo "firmware: no board/core or board/drivers sources yet"; exit 1; }
	$(ARM_CC) $(ARM_LDFLAGS) -Wl,-Map,$(FW_DIR)/rotorlink.map $(FW_PORT_OBJS) $(FW_APP_OBJS) -lm -o $@
	@if [ -f host/rotorlink/flash/image.py ]; then \
	    $(PY) -m rotorlink.flash.image stamp $@ || { rm -f $@; exit 1; }; \
	else echo "firmware: rotorlink.flash.image not there yet: image left unstamped"; fi

$(FW_DIR)/rotorlink.bin: $(FW_ELF)
	$(ARM_OBJCOPY) -O binary --gap-fill 0xff $< $@

$(FW_DIR)/rotorlink.hex: $(FW_ELF)
	$(ARM_OBJCOPY) -O ihex $< $@

$(FW_ST_ELF): $(FW_ST_OBJS) $(FW_PORT)/link.ld
	$(ARM_CC) $(ARM_LDFLAGS) -Wl,-Map,$(FW_DIR)/selftest.map $(FW_ST_OBJS) -o $@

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
