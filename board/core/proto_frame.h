/*
 * rotorlink framing: CRC-32, COBS and the streaming frame decoder.
 *
 * Implements protocol/SPEC.md sections 1 and 2. A frame before encoding is
 *     seq (u8) | id (u8) | payload (0..PROTO_MAX_PAYLOAD bytes) | CRC-32 (u32 LE)
 * where the CRC (zlib's CRC-32) covers the protocol version byte (not sent)
 * followed by seq, id and payload. The frame is COBS-encoded and ends with a
 * single 0x00 delimiter.
 *
 * No heap, no static state: the decoder lives in a caller-owned proto_rx,
 * so a board may run one per link. Nothing here blocks or allocates, and
 * every function is safe to call from the main loop at 1 kHz+ frame rates.
 * Not reentrant per proto_rx: feed one decoder from one context only
 * (the main loop, after the ISR has moved the bytes into a ring).
 *
 * Typical receive loop:
 *
 *     proto_rx rx;                 // once: proto_rx_init(&rx);
 *     proto_rx_event ev;
 *     while (n > 0) {
 *         size_t used = proto_rx_feed(&rx, data, n, &ev);
 *         data += used; n -= used;
 *         if (ev.result == PROTO_RX_MESSAGE) {
 *             proto_msg_t m;
 *             proto_unpack(ev.id, ev.payload, ev.len, &m); // cannot fail here
 *         } else if (ev.result != PROTO_RX_NONE) {
 *             // an error outcome; ev.id/ev.seq are meaningful for
 *             // PROTO_RX_UNKNOWN_ID and PROTO_RX_BAD_LENGTH (NACK them)
 *         }
 *     }
 */
#ifndef PROTO_FRAME_H
#define PROTO_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "proto_gen.h"

/* seq + id + CRC around the payload (SPEC.md 1). */
#define PROTO_FRAME_OVERHEAD 6u
/* Largest unencoded frame: 246 bytes. */
#define PROTO_FRAME_MAX_RAW (PROTO_MAX_PAYLOAD + PROTO_FRAME_OVERHEAD)
/* Most bytes a receiver collects before the delimiter: 247 (SPEC.md 2.1). */
#define PROTO_FRAME_MAX_COLLECT (PROTO_FRAME_MAX_RAW + 1u)
/* Largest encoded frame on the wire including its delimiter: 248. */
#define PROTO_FRAME_MAX_WIRE (PROTO_FRAME_MAX_COLLECT + 1u)
/* Wire size of a frame with an n-byte payload (n <= PROTO_MAX_PAYLOAD). */
#define PROTO_FRAME_WIRE_SIZE(n) ((size_t)(n) + PROTO_FRAME_OVERHEAD + 2u)

/* ---- CRC-32 (CRC-32/ISO-HDLC, zlib.crc32) -------------------------------- */

/* zlib-compatible running CRC: proto_crc32(0, p, n) == zlib.crc32(p), and
 * proto_crc32(proto_crc32(0, a, na), b, nb) == zlib.crc32(a + b). */
uint32_t proto_crc32(uint32_t crc, const uint8_t *p, size_t n);

/* ---- COBS (Cheshire and Baker, 1999) ------------------------------------- */

/* Bytes proto_cobs_encode needs for n input bytes: n + n/254 + 1. */
#define PROTO_COBS_MAX_ENCODED(n) ((size_t)(n) + (size_t)(n) / 254u + 1u)

/* Encodes n bytes into out (no delimiter written). The output is the
 * canonical encoding (the same bytes as Python's `cobs.cobs.encode`).
 * Returns the encoded length (>= 1), or 0 if cap < PROTO_COBS_MAX_ENCODED(n).
 * out must not overlap in. */
size_t proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

/* Decodes n encoded bytes (without the delimiter) into out; out may equal in
 * (in-place decoding is safe: the output never overtakes the input).
 * Returns false, leaving *out_len untouched, if a code byte points past the
 * end, a 0x00 appears in the input, or the output would exceed cap. An empty
 * input (no code byte at all) decodes to nothing. */
bool proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len);

/* ---- sending ------------------------------------------------------------- */

/* Builds one complete wire frame (COBS-encoded, delimiter included) into
 * out. Returns its length, PROTO_FRAME_WIRE_SIZE(n), or 0 if n exceeds
 * PROTO_MAX_PAYLOAD (which includes PROTO_PACK_ERROR) or cap is smaller than
 * PROTO_FRAME_WIRE_SIZE(n). payload may be NULL when n == 0. Does not check
 * the id or the payload length against the catalogue (a test must be able to
 * build bad frames); proto_pack_* produce correct payloads. */
size_t proto_encode_frame(uint8_t *out, size_t cap, uint8_t seq, uint8_t id,
                          const uint8_t *payload, size_t n);

/* ---- receiving ----------------------------------------------------------- */

/* The outcome of one non-empty frame, in SPEC.md 2's order of judgement. */
typedef enum {
    PROTO_RX_NONE = 0,       /* no frame completed yet: feed more bytes */
    PROTO_RX_MESSAGE,        /* 7. a valid message: ev.seq, ev.id, ev.payload, ev.len */
    PROTO_RX_OVERSIZE,       /* 1. more than 247 bytes before the delimiter */
    PROTO_RX_COBS,           /* 2. COBS code byte points past the end */
    PROTO_RX_TOO_SHORT,      /* 3. fewer than 6 bytes after decoding */
    PROTO_RX_CRC,            /* 4. CRC mismatch under every version byte 0..15 */
    PROTO_RX_WRONG_VERSION,  /* 4. CRC matches with version ev.version != PROTO_VERSION */
    PROTO_RX_UNKNOWN_ID,     /* 5. id not in the catalogue: ev.seq, ev.id */
    PROTO_RX_BAD_LENGTH,     /* 6. payload length wrong for ev.id: ev.seq, ev.id, ev.len */
} proto_rx_result;

/* The SPEC.md name of an outcome ("OVERSIZE", "CRC", ...), "MESSAGE" for a
 * message, "NONE" for PROTO_RX_NONE, "?" for anything else. */
const char *proto_rx_result_name(proto_rx_result r);

/* What the last completed frame produced. When result is PROTO_RX_NONE the
 * other members are not written. */
typedef struct {
    proto_rx_result result;
    /* seq and id: for MESSAGE, UNKNOWN_ID, BAD_LENGTH and WRONG_VERSION
     * (whose frame is intact, only of another version); 0 otherwise. */
    uint8_t seq;
    uint8_t id;
    /* For WRONG_VERSION: the version byte under which the CRC matched. */
    uint8_t version;
    /* For MESSAGE and BAD_LENGTH: the payload, pointing into the decoder's
     * buffer and valid until the next proto_rx_feed*() call; NULL otherwise. */
    const uint8_t *payload;
    size_t len;
} proto_rx_event;

/* Every outcome is counted (SPEC.md 2). frames_ok + cobs_errors + too_short
 * + oversize + crc_errors + wrong_version + unknown_id + bad_length is the
 * number of non-empty frames seen; seq_gaps sums (seq - expected) mod 256
 * over frames with a valid CRC (outcomes 5-7). Counters wrap at 2^32. */
typedef struct {
    uint32_t frames_ok;
    uint32_t cobs_errors;
    uint32_t too_short;
    uint32_t oversize;
    uint32_t crc_errors;
    uint32_t wrong_version;
    uint32_t unknown_id;
    uint32_t bad_length;
    uint32_t seq_gaps;
} proto_rx_counters;

/* The decoder. Caller-owned; treat every member but `counters` as private.
 * COBS is undone as the bytes arrive, so buf holds the decoded frame. */
typedef struct {
    uint8_t buf[PROTO_FRAME_MAX_COLLECT]; /* decoded bytes (never more than 246 of 247) */
    uint16_t collected;  /* encoded bytes seen since the last delimiter (saturates past 247) */
    uint16_t len;        /* decoded bytes in buf */
    uint8_t remaining;   /* bytes left in the current COBS group; 0: next is a code byte */
    uint8_t zero_due;    /* the current group ends in an implied 0x00 (code < 0xFF) */
    uint8_t have_seq;    /* a frame with a valid CRC has been seen */
    uint8_t expected_seq;
    proto_rx_counters counters;
} proto_rx;

/* Resets the decoder and its counters. */
void proto_rx_init(proto_rx *rx);

/* Consumes bytes from data up to and including the first delimiter that
 * ends a non-empty frame, judges that frame into *ev, and returns the number
 * of bytes consumed. If no frame completed, consumes all n bytes, sets
 * ev->result = PROTO_RX_NONE and returns n. Call again with the rest. */
size_t proto_rx_feed(proto_rx *rx, const uint8_t *data, size_t n, proto_rx_event *ev);

/* One byte at a time; returns ev->result. */
proto_rx_result proto_rx_feed_byte(proto_rx *rx, uint8_t byte, proto_rx_event *ev);

#endif /* PROTO_FRAME_H */
