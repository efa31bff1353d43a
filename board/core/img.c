#include "img.h"

#include <stddef.h>

#include "core_cfg.h"
#include "proto_frame.h"

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static void defaults(img_info *o)
{
    o->fw_major = CFG_FW_VERSION_MAJOR;
    o->fw_minor = CFG_FW_VERSION_MINOR;
    o->fw_patch = CFG_FW_VERSION_PATCH;
    o->build_id = CFG_BUILD_ID;
}

static void invalid(img_info *o, img_verdict v)
{
    o->state = IMG_INVALID;
    o->verdict = v;
    defaults(o);
}

void img_check(const uint8_t *base, uint32_t max_size, img_info *o)
{
    o->length = 0;
    o->crc_stored = 0;
    o->crc_computed = 0;
    if (base == NULL) {
        o->state = IMG_UNCHECKED;
        o->verdict = IMG_NO_IMAGE;
        defaults(o);
        return;
    }
    if (max_size < IMG_HEADER_OFFSET + IMG_HEADER_SIZE) {
        invalid(o, IMG_NO_IMAGE);
        return;
    }
    const uint8_t *h = base + IMG_HEADER_OFFSET;
    unsigned ff = 0, zz = 0;
    for (unsigned i = 0; i < IMG_HEADER_SIZE; i++) {
        ff += h[i] == 0xFFu;
        zz += h[i] == 0x00u;
    }
    if (ff == IMG_HEADER_SIZE || zz == IMG_HEADER_SIZE) {
        o->state = IMG_UNCHECKED;
        o->verdict = IMG_NO_HEADER;
        defaults(o);
        return;
    }
    if (rd32(h) != IMG_MAGIC) {
        invalid(o, IMG_BAD_MAGIC);
        return;
    }
    if (rd16(h + 4) != IMG_HEADER_VERSION) {
        invalid(o, IMG_BAD_VERSION);
        return;
    }
    if (rd16(h + 6) != PROTO_BOARD_ID) {
        invalid(o, IMG_BAD_BOARD);
        return;
    }
    o->length = rd32(h + 12);
    o->crc_stored = rd32(h + 16);
    if (o->length < IMG_HEADER_OFFSET + IMG_HEADER_SIZE || o->length > max_size) {
        invalid(o, IMG_BAD_LENGTH);
        return;
    }
    static const uint8_t zero[4] = {0, 0, 0, 0};
    uint32_t crc = proto_crc32(0, base, IMG_CRC_FIELD);
    crc = proto_crc32(crc, zero, sizeof zero);
    crc = proto_crc32(crc, base + IMG_CRC_FIELD + 4u, o->length - (IMG_CRC_FIELD + 4u));
    o->crc_computed = crc;
    if (crc != o->crc_stored) {
        invalid(o, IMG_BAD_CRC);
        return;
    }
    o->state = IMG_VALID;
    o->verdict = IMG_OK;
    o->fw_major = h[8];
    o->fw_minor = h[9];
    o->fw_patch = h[10];
    o->build_id = rd32(h + 20);
}

const char *img_verdict_name(img_verdict v)
{
    switch (v) {
    case IMG_OK: return "ok";
    case IMG_NO_IMAGE: return "no image";
    case IMG_NO_HEADER: return "no header (unstamped build)";
    case IMG_BAD_MAGIC: return "bad magic";
    case IMG_BAD_VERSION: return "bad header version";
    case IMG_BAD_BOARD: return "wrong board id";
    case IMG_BAD_LENGTH: return "bad length";
    case IMG_BAD_CRC: return "CRC mismatch";
    }
    return "?";
}
