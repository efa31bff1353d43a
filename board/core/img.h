/*
 * Self-check of the running image's header (protocol/IMAGE.md): a 32-byte
 * header at offset 0x200 with magic, header version, board id, version,
 * length, CRC-32 (zlib, over `length` bytes with the CRC field read as 0)
 * and build id. Pure: works on the bytes it is given.
 */
#ifndef IMG_H
#define IMG_H

#include <stdint.h>

#define IMG_HEADER_OFFSET 0x200u
#define IMG_HEADER_SIZE 32u
#define IMG_MAGIC 0x4D494C52u /* "RLIM" */
#define IMG_HEADER_VERSION 1u
#define IMG_CRC_FIELD (IMG_HEADER_OFFSET + 16u)

/* catalogue enum image_state */
typedef enum {
    IMG_INVALID = 0,
    IMG_VALID = 1,
    IMG_UNCHECKED = 2,
} img_state;

/* Why an image is invalid (for the boot TEXT and the tests). */
typedef enum {
    IMG_OK = 0,
    IMG_NO_IMAGE,      /* base is NULL or the flash is too small for a header */
    IMG_NO_HEADER,     /* header bytes all 0xFF or all 0x00: an unstamped build (UNCHECKED) */
    IMG_BAD_MAGIC,
    IMG_BAD_VERSION,   /* header version */
    IMG_BAD_BOARD,
    IMG_BAD_LENGTH,    /* shorter than the header's end, or beyond the flash */
    IMG_BAD_CRC,
} img_verdict;

typedef struct {
    img_state state;
    img_verdict verdict;
    uint8_t fw_major, fw_minor, fw_patch; /* from a valid header, else CFG_FW_VERSION_* */
    uint32_t build_id;                     /* from a valid header, else CFG_BUILD_ID */
    uint32_t length;                       /* header's length field (0 if no header) */
    uint32_t crc_stored, crc_computed;
} img_info;

/* Checks the image at base (max_size bytes of flash). UNCHECKED when base
 * is NULL or the header was never stamped (all 0xFF / all 0x00); INVALID
 * when a header is there but anything in it fails; VALID otherwise. */
void img_check(const uint8_t *base, uint32_t max_size, img_info *out);
const char *img_verdict_name(img_verdict v);

#endif /* IMG_H */
