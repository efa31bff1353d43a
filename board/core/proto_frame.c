/*
 * rotorlink framing: CRC-32, COBS and the streaming frame decoder
 * (protocol/SPEC.md sections 1 and 2). See proto_frame.h for the API.
 *
 * Implementation notes:
 *  - The decoder undoes COBS as bytes arrive (one pass, no second copy), so
 *    at the delimiter the decoded frame is already in rx->buf and only the
 *    CRC pass remains. The data bytes of a COBS block are copied in a tight
 *    loop (load, test for the delimiter, store); the size limit and the code
 *    bytes are handled once per block; past the 247-byte limit memchr()
 *    skips to the delimiter.
 *  - A CRC mismatch is told apart from another protocol version without 15
 *    more CRC passes: CRC-32 is linear over GF(2), so for a frame of n bytes
 *    after the version byte, crc(v, frame) ^ crc(PROTO_VERSION, frame) =
 *    Z^n(T[v ^ PROTO_VERSION]), where T is the table below and Z one CRC
 *    step on a zero byte. With the four basis values Z^n(T[1]), Z^n(T[2]),
 *    Z^n(T[4]), Z^n(T[8]) (4n table steps, on the error path only) every
 *    version 0..15 is checked by XOR. tests/c/test_proto_frame.c checks it
 *    against brute force.
 */
#include "proto_frame.h"

#include <string.h>

#if PROTO_VERSION > 15u
#error "the WRONG_VERSION check of SPEC.md 2.4 assumes a version byte in 0..15"
#endif

/* CRC-32/ISO-HDLC, reflected polynomial 0xEDB88320 (0x04C11DB7 bit-reversed),
 * one entry per byte value: T[i] = i shifted through 8 steps of the
 * reflected polynomial division (SPEC.md 1; zlib's crc32 uses the same
 * table). 1 KiB of flash; a byte costs one load, two XORs and a shift. */
static const uint32_t crc_table[256] = {
    0x00000000u, 0x77073096u, 0xee0e612cu, 0x990951bau, 0x076dc419u, 0x706af48fu,
    0xe963a535u, 0x9e6495a3u, 0x0edb8832u, 0x79dcb8a4u, 0xe0d5e91eu, 0x97d2d988u,
    0x09b64c2bu, 0x7eb17cbdu, 0xe7b82d07u, 0x90bf1d91u, 0x1db71064u, 0x6ab020f2u,
    0xf3b97148u, 0x84be41deu, 0x1adad47du, 0x6ddde4ebu, 0xf4d4b551u, 0x83d385c7u,
    0x136c9856u, 0x646ba8c0u, 0xfd62f97au, 0x8a65c9ecu, 0x14015c4fu, 0x63066cd9u,
    0xfa0f3d63u, 0x8d080df5u, 0x3b6e20c8u, 0x4c69105eu, 0xd56041e4u, 0xa2677172u,
    0x3c03e4d1u, 0x4b04d447u, 0xd20d85fdu, 0xa50ab56bu, 0x35b5a8fau, 0x42b2986cu,
    0xdbbbc9d6u, 0xacbcf940u, 0x32d86ce3u, 0x45df5c75u, 0xdcd60dcfu, 0xabd13d59u,
    0x26d930acu, 0x51de003au, 0xc8d75180u, 0xbfd06116u, 0x21b4f4b5u, 0x56b3c423u,
    0xcfba9599u, 0xb8bda50fu, 0x2802b89eu, 0x5f058808u, 0xc60cd9b2u, 0xb10be924u,
    0x2f6f7c87u, 0x58684c11u, 0xc1611dabu, 0xb6662d3du, 0x76dc4190u, 0x01db7106u,
    0x98d220bcu, 0xefd5102au, 0x71b18589u, 0x06b6b51fu, 0x9fbfe4a5u, 0xe8b8d433u,
    0x7807c9a2u, 0x0f00f934u, 0x9609a88eu, 0xe10e9818u, 0x7f6a0dbbu, 0x086d3d2du,
    0x91646c97u, 0xe6635c01u, 0x6b6b51f4u, 0x1c6c6162u, 0x856530d8u, 0xf262004eu,
    0x6c0695edu, 0x1b01a57bu, 0x8208f4c1u, 0xf50fc457u, 0x65b0d9c6u, 0x12b7e950u,
    0x8bbeb8eau, 0xfcb9887cu, 0x62dd1ddfu, 0x15da2d49u, 0x8cd37cf3u, 0xfbd44c65u,
    0x4db26158u, 0x3ab551ceu, 0xa3bc0074u, 0xd4bb30e2u, 0x4adfa541u, 0x3dd895d7u,
    0xa4d1c46du, 0xd3d6f4fbu, 0x4369e96au, 0x346ed9fcu, 0xad678846u, 0xda60b8d0u,
    0x44042d73u, 0x33031de5u, 0xaa0a4c5fu, 0xdd0d7cc9u, 0x5005713cu, 0x270241aau,
    0xbe0b1010u, 0xc90c2086u, 0x5768b525u, 0x206f85b3u, 0xb966d409u, 0xce61e49fu,
    0x5edef90eu, 0x29d9c998u, 0xb0d09822u, 0xc7d7a8b4u, 0x59b33d17u, 0x2eb40d81u,
    0xb7bd5c3bu, 0xc0ba6cadu, 0xedb88320u, 0x9abfb3b6u, 0x03b6e20cu, 0x74b1d29au,
    0xead54739u, 0x9dd277afu, 0x04db2615u, 0x73dc1683u, 0xe3630b12u, 0x94643b84u,
    0x0d6d6a3eu, 0x7a6a5aa8u, 0xe40ecf0bu, 0x9309ff9du, 0x0a00ae27u, 0x7d079eb1u,
    0xf00f9344u, 0x8708a3d2u, 0x1e01f268u, 0x6906c2feu, 0xf762575du, 0x806567cbu,
    0x196c3671u, 0x6e6b06e7u, 0xfed41b76u, 0x89d32be0u, 0x10da7a5au, 0x67dd4accu,
    0xf9b9df6fu, 0x8ebeeff9u, 0x17b7be43u, 0x60b08ed5u, 0xd6d6a3e8u, 0xa1d1937eu,
    0x38d8c2c4u, 0x4fdff252u, 0xd1bb67f1u, 0xa6bc5767u, 0x3fb506ddu, 0x48b2364bu,
    0xd80d2bdau, 0xaf0a1b4cu, 0x36034af6u, 0x41047a60u, 0xdf60efc3u, 0xa867df55u,
    0x316e8eefu, 0x4669be79u, 0xcb61b38cu, 0xbc66831au, 0x256fd2a0u, 0x5268e236u,
    0xcc0c7795u, 0xbb0b4703u, 0x220216b9u, 0x5505262fu, 0xc5ba3bbeu, 0xb2bd0b28u,
    0x2bb45a92u, 0x5cb36a04u, 0xc2d7ffa7u, 0xb5d0cf31u, 0x2cd99e8bu, 0x5bdeae1du,
    0x9b64c2b0u, 0xec63f226u, 0x756aa39cu, 0x026d930au, 0x9c0906a9u, 0xeb0e363fu,
    0x72076785u, 0x05005713u, 0x95bf4a82u, 0xe2b87a14u, 0x7bb12baeu, 0x0cb61b38u,
    0x92d28e9bu, 0xe5d5be0du, 0x7cdcefb7u, 0x0bdbdf21u, 0x86d3d2d4u, 0xf1d4e242u,
    0x68ddb3f8u, 0x1fda836eu, 0x81be16cdu, 0xf6b9265bu, 0x6fb077e1u, 0x18b74777u,
    0x88085ae6u, 0xff0f6a70u, 0x66063bcau, 0x11010b5cu, 0x8f659effu, 0xf862ae69u,
    0x616bffd3u, 0x166ccf45u, 0xa00ae278u, 0xd70dd2eeu, 0x4e048354u, 0x3903b3c2u,
    0xa7672661u, 0xd06016f7u, 0x4969474du, 0x3e6e77dbu, 0xaed16a4au, 0xd9d65adcu,
    0x40df0b66u, 0x37d83bf0u, 0xa9bcae53u, 0xdebb9ec5u, 0x47b2cf7fu, 0x30b5ffe9u,
    0xbdbdf21cu, 0xcabac28au, 0x53b39330u, 0x24b4a3a6u, 0xbad03605u, 0xcdd70693u,
    0x54de5729u, 0x23d967bfu, 0xb3667a2eu, 0xc4614ab8u, 0x5d681b02u, 0x2a6f2b94u,
    0xb40bbe37u, 0xc30c8ea1u, 0x5a05df1bu, 0x2d02ef8du,
};

/* One table step. A macro, so -Os cannot turn the hot loops into calls. */
#define CRC_STEP(r, b) (crc_table[((r) ^ (b)) & 0xFFu] ^ ((r) >> 8))

static inline uint32_t crc_step(uint32_t r, uint8_t b)
{
    return CRC_STEP(r, b);
}

/* The CRC register (before the final XOR) after the implicit version byte. */
#define CRC_REG_AFTER_VERSION (crc_table[0xFFu ^ PROTO_VERSION] ^ 0x00FFFFFFu)

uint32_t proto_crc32(uint32_t crc, const uint8_t *p, size_t n)
{
    uint32_t r = crc ^ 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        r = CRC_STEP(r, p[i]);
    }
    return r ^ 0xFFFFFFFFu;
}

/* ---- COBS ----------------------------------------------------------------- */

/* Streaming encoder: the output of one call sequence of cobs_put() is the
 * canonical encoding (a block that ends at 254 data bytes is closed by its
 * 0xFF code; a new block is opened only if more input follows). */
typedef struct {
    uint8_t *out;
    size_t o;        /* next output index */
    size_t code_at;  /* index of the current block's code byte */
    uint8_t code;    /* 1 + data bytes in the current block */
    uint8_t after_ff; /* the current block was opened by a full 0xFF block */
} cobs_enc;

static inline void cobs_begin(cobs_enc *e, uint8_t *out)
{
    e->out = out;
    e->code_at = 0;
    e->o = 1;
    e->code = 1;
    e->after_ff = 0;
}

static inline void cobs_put(cobs_enc *e, uint8_t b)
{
    e->after_ff = 0;
    if (b == 0) {
        e->out[e->code_at] = e->code;
        e->code_at = e->o++;
        e->code = 1;
        return;
    }
    e->out[e->o++] = b;
    if (++e->code == 0xFFu) {
        e->out[e->code_at] = 0xFFu;
        e->code_at = e->o++;
        e->code = 1;
        e->after_ff = 1;
    }
}

/* Returns the encoded length. */
static inline size_t cobs_end(cobs_enc *e)
{
    if (e->after_ff) {
        return e->o - 1; /* the block opened after 0xFF stayed empty: drop it */
    }
    e->out[e->code_at] = e->code;
    return e->o;
}

size_t proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    if (cap < PROTO_COBS_MAX_ENCODED(n)) {
        return 0;
    }
    cobs_enc e;
    cobs_begin(&e, out);
    for (size_t i = 0; i < n; i++) {
        cobs_put(&e, in[i]);
    }
    return cobs_end(&e);
}

bool proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    size_t i = 0;
    size_t o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || code > n - i) {
            return false; /* a 0x00 code, or a block running past the end */
        }
        i++;
        for (uint8_t k = 1; k < code; k++) {
            uint8_t b = in[i++];
            if (b == 0 || o >= cap) {
                return false;
            }
            out[o++] = b;
        }
        if (code != 0xFFu && i < n) {
            if (o >= cap) {
                return false;
            }
            out[o++] = 0;
        }
    }
    *out_len = o;
    return true;
}

/* ---- sending -------------------------------------------------------------- */

size_t proto_encode_frame(uint8_t *out, size_t cap, uint8_t seq, uint8_t id,
                          const uint8_t *payload, size_t n)
{
    if (n > PROTO_MAX_PAYLOAD || cap < PROTO_FRAME_WIRE_SIZE(n)) {
        return 0;
    }
    uint32_t r = CRC_REG_AFTER_VERSION;
    cobs_enc e;
    cobs_begin(&e, out);
    r = crc_step(r, seq);
    cobs_put(&e, seq);
    r = crc_step(r, id);
    cobs_put(&e, id);
    for (size_t i = 0; i < n; i++) {
        r = crc_step(r, payload[i]);
        cobs_put(&e, payload[i]);
    }
    r ^= 0xFFFFFFFFu;
    cobs_put(&e, (uint8_t)r);
    cobs_put(&e, (uint8_t)(r >> 8));
    cobs_put(&e, (uint8_t)(r >> 16));
    cobs_put(&e, (uint8_t)(r >> 24));
    size_t len = cobs_end(&e);
    out[len++] = 0x00; /* delimiter */
    return len;
}

/* ---- receiving ------------------------------------------------------------ */

const char *proto_rx_result_name(proto_rx_result r)
{
    switch (r) {
    case PROTO_RX_NONE:
        return "NONE";
    case PROTO_RX_MESSAGE:
        return "MESSAGE";
    case PROTO_RX_OVERSIZE:
        return "OVERSIZE";
    case PROTO_RX_COBS:
        return "COBS";
    case PROTO_RX_TOO_SHORT:
        return "TOO_SHORT";
    case PROTO_RX_CRC:
        return "CRC";
    case PROTO_RX_WRONG_VERSION:
        return "WRONG_VERSION";
    case PROTO_RX_UNKNOWN_ID:
        return "UNKNOWN_ID";
    case PROTO_RX_BAD_LENGTH:
        return "BAD_LENGTH";
    }
    return "?";
}

static inline void rx_frame_reset(proto_rx *rx)
{
    rx->collected = 0;
    rx->len = 0;
    rx->remaining = 0;
    rx->zero_due = 0;
}

void proto_rx_init(proto_rx *rx)
{
    memset(rx, 0, sizeof *rx);
}

/* The version byte under which a frame whose CRC failed would check out, or
 * -1. diff = computed CRC ^ received CRC, n = bytes after the version byte. */
static int other_version(uint32_t diff, size_t n)
{
    uint32_t basis[4] = {crc_table[1], crc_table[2], crc_table[4], crc_table[8]};
    for (size_t i = 0; i < n; i++) {
        for (size_t k = 0; k < 4; k++) {
            basis[k] = crc_step(basis[k], 0);
        }
    }
    for (unsigned u = 1; u < 16u; u++) {
        uint32_t d = 0;
        for (unsigned k = 0; k < 4u; k++) {
            if (u & (1u << k)) {
                d ^= basis[k];
            }
        }
        if (d == diff) {
            return (int)(u ^ PROTO_VERSION);
        }
    }
    return -1;
}

/* Judges the frame collected so far (SPEC.md 2, steps 1-7). */
static proto_rx_result rx_judge(proto_rx *rx, proto_rx_event *ev)
{
    proto_rx_counters *c = &rx->counters;
    ev->seq = 0;
    ev->id = 0;
    ev->version = 0;
    ev->payload = NULL;
    ev->len = 0;
    if (rx->collected > PROTO_FRAME_MAX_COLLECT) {
        c->oversize++;
        return PROTO_RX_OVERSIZE;
    }
    if (rx->remaining != 0) {
        c->cobs_errors++;
        return PROTO_RX_COBS;
    }
    size_t len = rx->len;
    if (len < PROTO_FRAME_OVERHEAD) {
        c->too_short++;
        return PROTO_RX_TOO_SHORT;
    }
    const uint8_t *buf = rx->buf;
    size_t body = len - 4u;
    uint32_t r = CRC_REG_AFTER_VERSION;
    for (size_t i = 0; i < body; i++) {
        r = CRC_STEP(r, buf[i]);
    }
    r ^= 0xFFFFFFFFu;
    uint32_t got = (uint32_t)buf[body] | ((uint32_t)buf[body + 1] << 8) |
                   ((uint32_t)buf[body + 2] << 16) | ((uint32_t)buf[body + 3] << 24);
    uint8_t seq = buf[0];
    uint8_t id = buf[1];
    if (r != got) {
        int v = other_version(r ^ got, body);
        if (v >= 0) {
            ev->seq = seq;
            ev->id = id;
            ev->version = (uint8_t)v;
            c->wrong_version++;
            return PROTO_RX_WRONG_VERSION;
        }
        c->crc_errors++;
        return PROTO_RX_CRC;
    }
    /* A valid CRC: count lost frames from the sequence number (SPEC.md 2). */
    if (rx->have_seq) {
        c->seq_gaps += (uint8_t)(seq - rx->expected_seq);
    }
    rx->have_seq = 1;
    rx->expected_seq = (uint8_t)(seq + 1u);
    ev->seq = seq;
    ev->id = id;
    const proto_msg_info_t *info = proto_msg_info(id);
    if (info == NULL) {
        c->unknown_id++;
        return PROTO_RX_UNKNOWN_ID;
    }
    size_t plen = body - 2u;
    ev->payload = buf + 2;
    ev->len = plen;
    if (plen < info->fixed_size || plen > (size_t)info->fixed_size + info->max_tail) {
        c->bad_length++;
        return PROTO_RX_BAD_LENGTH;
    }
    c->frames_ok++;
    return PROTO_RX_MESSAGE;
}

size_t proto_rx_feed(proto_rx *rx, const uint8_t *data, size_t n, proto_rx_event *ev)
{
    /* The per-byte state lives in locals: stores into buf (uint8_t) may alias
     * anything, so fields read through rx would be reloaded after each one. */
    uint8_t *buf = rx->buf;
    size_t collected = rx->collected;
    size_t len = rx->len;
    size_t remaining = rx->remaining;
    uint8_t zero_due = rx->zero_due;
    size_t i = 0;
    while (i < n) {
        uint8_t b = data[i];
        if (b == 0) {
            i++;
            if (collected == 0) {
                continue; /* empty frame: ignored, not counted */
            }
            rx->collected = (uint16_t)collected;
            rx->len = (uint16_t)len;
            rx->remaining = (uint8_t)remaining;
            ev->result = rx_judge(rx, ev);
            rx_frame_reset(rx);
            return i;
        }
        if (collected >= PROTO_FRAME_MAX_COLLECT) {
            /* SPEC.md 2.1: stop storing at 247, discard up to the next 0x00 */
            collected = PROTO_FRAME_MAX_COLLECT + 1u;
            const uint8_t *z = memchr(data + i, 0, n - i);
            i = z != NULL ? (size_t)(z - data) : n;
            continue;
        }
        if (remaining == 0) {
            /* a code byte: ends the previous block (with its implied zero) */
            if (zero_due) {
                buf[len++] = 0;
            }
            remaining = (size_t)b - 1u;
            zero_due = b != 0xFFu;
            collected++;
            i++;
            continue;
        }
        /* a block's data bytes: copy the run in one tight loop, bounded by the
         * block, the input and the 247-byte limit, stopping at a delimiter */
        size_t k = remaining;
        if (k > n - i) {
            k = n - i;
        }
        if (k > PROTO_FRAME_MAX_COLLECT - collected) {
            k = PROTO_FRAME_MAX_COLLECT - collected;
        }
        const uint8_t *src = data + i;
        uint8_t *dst = buf + len;
        size_t j = 0;
        while (j < k && src[j] != 0) {
            dst[j] = src[j];
            j++;
        }
        len += j;
        collected += j;
        remaining -= j;
        i += j;
    }
    rx->collected = (uint16_t)collected;
    rx->len = (uint16_t)len;
    rx->remaining = (uint8_t)remaining;
    rx->zero_due = zero_due;
    ev->result = PROTO_RX_NONE;
    return n;
}

proto_rx_result proto_rx_feed_byte(proto_rx *rx, uint8_t byte, proto_rx_event *ev)
{
    /* The same state machine as proto_rx_feed, one byte, on rx directly. */
    if (byte == 0) {
        if (rx->collected == 0) {
            ev->result = PROTO_RX_NONE; /* empty frame: ignored, not counted */
            return PROTO_RX_NONE;
        }
        ev->result = rx_judge(rx, ev);
        rx_frame_reset(rx);
        return ev->result;
    }
    ev->result = PROTO_RX_NONE;
    if (rx->collected >= PROTO_FRAME_MAX_COLLECT) {
        rx->collected = PROTO_FRAME_MAX_COLLECT + 1u;
    } else {
        rx->collected++;
        if (rx->remaining != 0) {
            rx->buf[rx->len++] = byte;
            rx->remaining--;
        } else {
            if (rx->zero_due) {
                rx->buf[rx->len++] = 0;
            }
            rx->remaining = (uint8_t)(byte - 1u);
            rx->zero_due = byte != 0xFFu;
        }
    }
    return PROTO_RX_NONE;
}
