/* A minimal STM32F405 image for the flasher's tests: vector table, the
 * rotorlink image header at 0x08000200 (protocol/IMAGE.md, placeholder
 * fields that `stamp` fills), a const table of FW_FILL bytes to give the
 * image a chosen size across sectors, and initialised .data (stored in flash
 * after .text, copied to RAM: a second loadable segment by physical address). */
#include <stdint.h>

#ifndef FW_FILL
#define FW_FILL 1024
#endif
#ifndef FW_BOARD_ID
#define FW_BOARD_ID 0x0405
#endif

struct rl_image_header {
    uint32_t magic;
    uint16_t header_version;
    uint16_t board_id;
    uint8_t fw_major, fw_minor, fw_patch, reserved0;
    uint32_t length, crc, build_id, load_address, reserved1;
};

__attribute__((section(".rl_header"), used)) const struct rl_image_header rl_header = {
    0x4D494C52u, 1u, FW_BOARD_ID, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0x08000000u, 0u,
};

extern uint32_t _estack;
void reset_handler(void);

__attribute__((section(".vectors"), used)) const void *const vectors[98] = {
    &_estack, (const void *)reset_handler,
};

/* Values that are not 0xFF, so erased flash never passes for written. */
#define R4(i) (uint8_t)((i) * 37u + 11u), (uint8_t)((i) * 37u + 12u), \
              (uint8_t)((i) * 37u + 13u), (uint8_t)((i) * 37u + 14u)
__attribute__((used)) const uint8_t fill_table[FW_FILL] = { R4(0), R4(1), R4(2) };

volatile uint32_t counter = 0x12345678u;

void reset_handler(void) {
    uint32_t sum = 0;
    for (uint32_t i = 0; i < FW_FILL; i++) {
        sum += fill_table[i];
    }
    for (;;) {
        counter += sum;
    }
}
