/*
 * The 32-byte image header of protocol/IMAGE.md, placed at image offset
 * 0x200 by link.ld. The build leaves length, CRC and build id at 0; the
 * stamp step (`python -m rotorlink.flash.image stamp`) fills them in after
 * linking.
 */
#include <stdint.h>

#ifndef CFG_FW_MAJOR
#define CFG_FW_MAJOR 0
#endif
#ifndef CFG_FW_MINOR
#define CFG_FW_MINOR 1
#endif
#ifndef CFG_FW_PATCH
#define CFG_FW_PATCH 0
#endif

typedef struct {
    uint32_t magic;
    uint16_t header_version;
    uint16_t board_id;
    uint8_t fw_major;
    uint8_t fw_minor;
    uint8_t fw_patch;
    uint8_t reserved0;
    uint32_t length;
    uint32_t crc;
    uint32_t build_id;
    uint32_t load_address;
    uint32_t reserved1;
} image_header;

_Static_assert(sizeof(image_header) == 32, "protocol/IMAGE.md: the header is 32 bytes");

__attribute__((section(".image_header"), used)) const image_header port_image_header = {
    .magic = 0x4D494C52u, /* "RLIM" */
    .header_version = 1u,
    .board_id = 0x0405u, /* catalogue protocol.board_id */
    .fw_major = CFG_FW_MAJOR,
    .fw_minor = CFG_FW_MINOR,
    .fw_patch = CFG_FW_PATCH,
    .load_address = 0x08000000u,
};
