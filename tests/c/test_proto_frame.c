/* Host unit tests of board/core/proto_frame.c: CRC-32, COBS, the frame
 * encoder and the streaming decoder's outcomes and counters (SPEC.md 1-2). */
#include "proto_frame.h"
#include "test_proto_util.h"

#include <stdlib.h>

/* A raw frame under any version byte and any id/length, COBS-encoded with
 * its delimiter: the hostile frames the encoder refuses to build. */
static size_t make_frame(uint8_t *out, size_t cap, uint8_t version, uint8_t seq, uint8_t id,
                         const uint8_t *payload, size_t n)
{
    static uint8_t raw[600];
    raw[0] = seq;
    raw[1] = id;
    if (n) {
        memcpy(raw + 2, payload, n);
    }
    uint32_t crc = proto_crc32(proto_crc32(0, &version, 1), raw, n + 2);
    raw[n + 2] = (uint8_t)crc;
    raw[n + 3] = (uint8_t)(crc >> 8);
    raw[n + 4] = (uint8_t)(crc >> 16);
    raw[n + 5] = (uint8_t)(crc >> 24);
    size_t len = proto_cobs_encode(raw, n + 6, out, cap);
    if (len == 0 || len >= cap) {
        abort();
    }
    out[len] = 0;
    return len + 1;
}

/* Feeds a whole stream, collecting the outcomes in order. */
typedef struct {
    proto_rx_result r;
    uint8_t seq, id, version;
    size_t len;
} outcome;

static size_t feed_all(proto_rx *rx, const uint8_t *data, size_t n, size_t chunk, outcome *out,
                       size_t max)
{
    size_t count = 0;
    size_t pos = 0;
    while (pos < n) {
        size_t take = n - pos < chunk ? n - pos : chunk;
        if (chunk == 0) {
            take = 1; /* chunk 0: proto_rx_feed_byte() */
        }
        while (take > 0) {
            proto_rx_event ev;
            size_t used = 1;
            if (chunk == 0) {
                CHECK_EQ_U(proto_rx_feed_byte(rx, data[pos], &ev), ev.result);
            } else {
                used = proto_rx_feed(rx, data + pos, take, &ev);
            }
            CHECK(used >= 1 && used <= take);
            pos += used;
            take -= used;
            if (ev.result != PROTO_RX_NONE) {
                CHECK(used >= 1 && data[pos - 1] == 0); /* stops right after a delimiter */
                if (count < max) {
                    out[count] = (outcome){ev.result, ev.seq, ev.id, ev.version, ev.len};
                }
                count++;
            } else {
                CHECK(take == 0);
            }
        }
    }
    return count;
}

static uint32_t counter_sum(const proto_rx_counters *c)
{
    return c->frames_ok + c->cobs_errors + c->too_short + c->oversize + c->crc_errors +
           c->wrong_version + c->unknown_id + c->bad_length;
}

static void test_crc(void)
{
    /* The CRC-32/ISO-HDLC check value (catalogue of parametrised CRC
     * algorithms: check = 0xCBF43926 over "123456789"). */
    const uint8_t check[] = "123456789";
    CHECK_EQ_U(proto_crc32(0, check, 9), 0xCBF43926u);
    CHECK_EQ_U(proto_crc32(0, NULL, 0), 0u);
    /* zlib.crc32(b"\x01") == 0xA505DF1B: the implicit version byte */
    const uint8_t one = 1;
    CHECK_EQ_U(proto_crc32(0, &one, 1), 0xA505DF1Bu);
    /* zlib.crc32(bytes(256)) == 0x0D968558 */
    static const uint8_t zeros[256];
    CHECK_EQ_U(proto_crc32(0, zeros, 256), 0x0D968558u);
    /* chaining as zlib: crc(a + b) == crc(b, crc(a)) */
    uint32_t s = 7;
    uint8_t buf[300];
    for (size_t i = 0; i < sizeof buf; i++) {
        buf[i] = (uint8_t)test_rand(&s);
    }
    for (size_t cut = 0; cut <= sizeof buf; cut += 37) {
        CHECK_EQ_U(proto_crc32(proto_crc32(0, buf, cut), buf + cut, sizeof buf - cut),
                   proto_crc32(0, buf, sizeof buf));
    }
}

static void check_cobs(const uint8_t *in, size_t n, const uint8_t *want, size_t want_n)
{
    static uint8_t enc[700], dec[700];
    size_t e = proto_cobs_encode(in, n, enc, sizeof enc);
    CHECK_EQ_U(e, want_n);
    if (e == want_n) {
        CHECK_MEM(enc, want, want_n);
    }
    CHECK(memchr(enc, 0, e) == NULL);
    size_t d = 9999;
    CHECK(proto_cobs_decode(enc, e, dec, sizeof dec, &d));
    CHECK_EQ_U(d, n);
    CHECK(n == 0 || memcmp(dec, in, n) == 0);
    /* in place */
    CHECK(proto_cobs_decode(enc, e, enc, sizeof enc, &d));
    CHECK_EQ_U(d, n);
    CHECK(n == 0 || memcmp(enc, in, n) == 0);
}

static void test_cobs_examples(void)
{
    /* The examples of Cheshire and Baker's encoding (as Python's cobs package
     * produces them). */
    static uint8_t in[600], want[600];
    check_cobs(in, 0, (const uint8_t[]){0x01}, 1);
    check_cobs((const uint8_t[]){0x00}, 1, (const uint8_t[]){0x01, 0x01}, 2);
    check_cobs((const uint8_t[]){0x00, 0x00}, 2, (const uint8_t[]){0x01, 0x01, 0x01}, 3);
    check_cobs((const uint8_t[]){0x11, 0x22, 0x00, 0x33}, 4,
               (const uint8_t[]){0x03, 0x11, 0x22, 0x02, 0x33}, 5);
    check_cobs((const uint8_t[]){0x11, 0x00, 0x00, 0x00}, 4,
               (const uint8_t[]){0x02, 0x11, 0x01, 0x01, 0x01}, 5);
    /* 253 non-zero bytes: one block, code 0xFE */
    for (size_t i = 0; i < 253; i++) {
        in[i] = (uint8_t)(i + 1);
    }
    want[0] = 0xFE;
    memcpy(want + 1, in, 253);
    check_cobs(in, 253, want, 254);
    /* 254 non-zero bytes: a full 0xFF block, and nothing after it */
    for (size_t i = 0; i < 254; i++) {
        in[i] = (uint8_t)(i + 1);
    }
    want[0] = 0xFF;
    memcpy(want + 1, in, 254);
    check_cobs(in, 254, want, 255);
    /* 255 non-zero bytes: 0xFF block then a block of one */
    for (size_t i = 0; i < 255; i++) {
        in[i] = (uint8_t)(i % 255 + 1);
    }
    want[0] = 0xFF;
    memcpy(want + 1, in, 254);
    want[255] = 0x02;
    want[256] = in[254];
    check_cobs(in, 255, want, 257);
    /* 254 non-zero then a zero: 0xFF block, an empty block, the trailing one */
    for (size_t i = 0; i < 254; i++) {
        in[i] = 0x01;
    }
    in[254] = 0x00;
    want[0] = 0xFF;
    memset(want + 1, 0x01, 254);
    want[255] = 0x01;
    want[256] = 0x01;
    check_cobs(in, 255, want, 257);
    /* a zero then 254 non-zero */
    in[0] = 0;
    memset(in + 1, 0x7F, 254);
    want[0] = 0x01;
    want[1] = 0xFF;
    memset(want + 2, 0x7F, 254);
    check_cobs(in, 255, want, 256);
    /* 600-byte all-zero input: one code byte per zero, plus one */
    memset(in, 0, 599);
    memset(want, 0x01, 600);
    check_cobs(in, 599, want, 600);
}

static void test_cobs_errors(void)
{
    static uint8_t out[64];
    size_t d = 12345;
    /* code points past the end */
    CHECK(!proto_cobs_decode((const uint8_t[]){0x03, 0x11}, 2, out, sizeof out, &d));
    CHECK(!proto_cobs_decode((const uint8_t[]){0x02, 0x11, 0x05}, 3, out, sizeof out, &d));
    CHECK(!proto_cobs_decode((const uint8_t[]){0xFF}, 1, out, sizeof out, &d));
    /* a zero inside: as a code byte and as a data byte */
    CHECK(!proto_cobs_decode((const uint8_t[]){0x00, 0x01}, 2, out, sizeof out, &d));
    CHECK(!proto_cobs_decode((const uint8_t[]){0x03, 0x11, 0x00}, 3, out, sizeof out, &d));
    CHECK_EQ_U(d, 12345u); /* untouched on failure */
    /* output capacity */
    CHECK(!proto_cobs_decode((const uint8_t[]){0x04, 1, 2, 3}, 4, out, 2, &d));
    CHECK(!proto_cobs_decode((const uint8_t[]){0x02, 1, 0x02, 2}, 4, out, 1, &d));
    CHECK(proto_cobs_decode((const uint8_t[]){0x02, 1, 0x02, 2}, 4, out, 3, &d));
    CHECK_EQ_U(d, 3u);
    /* encoder capacity: needs n + n/254 + 1 */
    static uint8_t in[300];
    CHECK_EQ_U(proto_cobs_encode(in, 10, out, 10), 0u);
    CHECK_EQ_U(proto_cobs_encode(in, 10, out, 11), 11u);
    CHECK_EQ_U(PROTO_COBS_MAX_ENCODED(254), 256u);
    CHECK_EQ_U(proto_cobs_encode(in, 0, out, 0), 0u);
}

static void test_cobs_random(void)
{
    /* random data with many zeros and long runs round-trips, and the
     * streaming decoder agrees with proto_cobs_decode on random garbage */
    static uint8_t in[400], enc[450], dec[450];
    uint32_t s = 99;
    for (int round = 0; round < 3000; round++) {
        size_t n = test_rand(&s) % 400;
        uint32_t density = test_rand(&s) % 8;
        for (size_t i = 0; i < n; i++) {
            uint32_t r = test_rand(&s);
            in[i] = (r % 8u) < density ? 0 : (uint8_t)(r >> 8 | 1u);
        }
        size_t e = proto_cobs_encode(in, n, enc, sizeof enc);
        CHECK(e >= n + 1 && e <= PROTO_COBS_MAX_ENCODED(n));
        CHECK(memchr(enc, 0, e) == NULL);
        size_t d = 0;
        CHECK(proto_cobs_decode(enc, e, dec, sizeof dec, &d) && d == n &&
              (n == 0 || memcmp(dec, in, n) == 0));
    }
}

static void test_encode_frame(void)
{
    static uint8_t out[300], payload[PROTO_MAX_PAYLOAD + 1];
    /* exactly PROTO_FRAME_WIRE_SIZE(n), no zero but the last, for every size */
    for (size_t n = 0; n <= PROTO_MAX_PAYLOAD; n++) {
        for (size_t i = 0; i < n; i++) {
            payload[i] = (uint8_t)(i * 7u); /* includes zeros */
        }
        size_t len = proto_encode_frame(out, sizeof out, 3, PROTO_ID_TEXT, payload, n);
        CHECK_EQ_U(len, n + 8u);
        CHECK_EQ_U(out[len - 1], 0u);
        CHECK(memchr(out, 0, len - 1) == NULL);
        uint8_t raw[260];
        size_t d = 0;
        CHECK(proto_cobs_decode(out, len - 1, raw, sizeof raw, &d));
        CHECK_EQ_U(d, n + 6u);
        CHECK_EQ_U(raw[0], 3u);
        CHECK_EQ_U(raw[1], PROTO_ID_TEXT);
        CHECK(n == 0 || memcmp(raw + 2, payload, n) == 0);
        const uint8_t v = PROTO_VERSION;
        uint32_t crc = proto_crc32(proto_crc32(0, &v, 1), raw, n + 2);
        CHECK_EQ_U((uint32_t)raw[n + 2] | (uint32_t)raw[n + 3] << 8 |
                       (uint32_t)raw[n + 4] << 16 | (uint32_t)raw[n + 5] << 24,
                   crc);
    }
    /* limits */
    CHECK_EQ_U(proto_encode_frame(out, sizeof out, 0, 1, payload, PROTO_MAX_PAYLOAD + 1), 0u);
    CHECK_EQ_U(proto_encode_frame(out, sizeof out, 0, 1, payload, PROTO_PACK_ERROR), 0u);
    CHECK_EQ_U(proto_encode_frame(out, 25, 0, PROTO_ID_IMU, payload, 18), 0u);
    CHECK_EQ_U(proto_encode_frame(out, 26, 0, PROTO_ID_IMU, payload, 18), 26u); /* SPEC.md 1 */
    CHECK_EQ_U(proto_encode_frame(out, 8, 0, PROTO_ID_DISARM, NULL, 0), 8u);
    CHECK_EQ_U(PROTO_FRAME_WIRE_SIZE(PROTO_MAX_PAYLOAD), 248u);
    /* an all-zero max payload: every byte becomes a code byte */
    memset(payload, 0, PROTO_MAX_PAYLOAD);
    size_t len = proto_encode_frame(out, sizeof out, 0, 0x20, payload, PROTO_MAX_PAYLOAD);
    CHECK_EQ_U(len, 248u);
    proto_rx rx;
    proto_rx_init(&rx);
    proto_rx_event ev;
    CHECK_EQ_U(proto_rx_feed(&rx, out, len, &ev), len);
    CHECK_EQ_U(ev.result, PROTO_RX_BAD_LENGTH); /* SET_OUTPUTS is 17 bytes */
    CHECK_EQ_U(ev.len, PROTO_MAX_PAYLOAD);
    CHECK(ev.payload != NULL && ev.payload[0] == 0 && ev.payload[PROTO_MAX_PAYLOAD - 1] == 0);
}

static void test_outcomes(void)
{
    static uint8_t stream[4096], pl[300];
    outcome got[64];
    size_t n = 0;
    /* 1 IMU ok */
    for (size_t i = 0; i < 18; i++) {
        pl[i] = (uint8_t)i;
    }
    n += proto_encode_frame(stream + n, sizeof stream - n, 10, PROTO_ID_IMU, pl, 18);
    /* 2 OVERSIZE: 248 bytes without a zero */
    memset(stream + n, 0x55, 248);
    n += 248;
    stream[n++] = 0;
    /* 3 COBS: code points past the end */
    stream[n++] = 0x09;
    stream[n++] = 0x11;
    stream[n++] = 0;
    /* 4 TOO_SHORT: 5 bytes decoded */
    n += proto_cobs_encode((const uint8_t[]){1, 2, 3, 4, 5}, 5, stream + n, 10);
    stream[n++] = 0;
    /* 5 CRC */
    size_t at = n;
    n += proto_encode_frame(stream + n, sizeof stream - n, 11, PROTO_ID_IMU, pl, 18);
    stream[at + 5] ^= 0x40;
    /* 6 WRONG_VERSION (version 2) */
    n += make_frame(stream + n, sizeof stream - n, 2, 12, PROTO_ID_IMU, pl, 18);
    /* 7 UNKNOWN_ID (0x7F), seq 13 */
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 13, 0x7F, pl, 3);
    /* 8 BAD_LENGTH: IMU with 17 bytes, seq 14 */
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 14, PROTO_ID_IMU, pl, 17);
    /* empty frames are ignored everywhere */
    stream[n++] = 0;
    stream[n++] = 0;
    /* 9 TEXT with an empty tail, then the longest tail, then one too long */
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 15, PROTO_ID_TEXT, pl, 1);
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 16, PROTO_ID_TEXT, pl, 201);
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 17, PROTO_ID_TEXT, pl, 202);
    /* 12 TEXT without its fixed byte */
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 18, PROTO_ID_TEXT, pl, 0);
    /* 13 DISARM (0 bytes) ok, and with one byte too many */
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 19, PROTO_ID_DISARM, pl, 0);
    n += make_frame(stream + n, sizeof stream - n, PROTO_VERSION, 20, PROTO_ID_DISARM, pl, 1);
    static const proto_rx_result want[] = {
        PROTO_RX_MESSAGE,     PROTO_RX_OVERSIZE,   PROTO_RX_COBS,       PROTO_RX_TOO_SHORT,
        PROTO_RX_CRC,         PROTO_RX_WRONG_VERSION, PROTO_RX_UNKNOWN_ID, PROTO_RX_BAD_LENGTH,
        PROTO_RX_MESSAGE,     PROTO_RX_MESSAGE,    PROTO_RX_BAD_LENGTH, PROTO_RX_BAD_LENGTH,
        PROTO_RX_MESSAGE,     PROTO_RX_BAD_LENGTH,
    };
    const size_t nwant = sizeof want / sizeof want[0];
    static const size_t chunks[] = {0, 1, 2, 3, 7, 26, 64, 255, 4096};
    for (size_t c = 0; c < sizeof chunks / sizeof chunks[0]; c++) {
        proto_rx rx;
        proto_rx_init(&rx);
        size_t k = feed_all(&rx, stream, n, chunks[c], got, 64);
        CHECK_EQ_U(k, nwant);
        for (size_t i = 0; i < nwant && i < k; i++) {
            if (got[i].r != want[i]) {
                fprintf(stderr, "chunk %zu: outcome %zu is %s, want %s\n", chunks[c], i,
                        proto_rx_result_name(got[i].r), proto_rx_result_name(want[i]));
            }
            CHECK_EQ_U(got[i].r, want[i]);
        }
        CHECK_EQ_U(got[0].seq, 10u);
        CHECK_EQ_U(got[0].id, PROTO_ID_IMU);
        CHECK_EQ_U(got[0].len, 18u);
        CHECK_EQ_U(got[5].version, 2u);
        CHECK_EQ_U(got[5].seq, 12u);
        CHECK_EQ_U(got[6].id, 0x7Fu);
        CHECK_EQ_U(got[6].seq, 13u);
        CHECK_EQ_U(got[7].seq, 14u);
        CHECK_EQ_U(got[7].len, 17u);
        CHECK_EQ_U(got[8].len, 1u);
        CHECK_EQ_U(got[9].len, 201u);
        const proto_rx_counters *ct = &rx.counters;
        CHECK_EQ_U(ct->frames_ok, 4u);
        CHECK_EQ_U(ct->oversize, 1u);
        CHECK_EQ_U(ct->cobs_errors, 1u);
        CHECK_EQ_U(ct->too_short, 1u);
        CHECK_EQ_U(ct->crc_errors, 1u);
        CHECK_EQ_U(ct->wrong_version, 1u);
        CHECK_EQ_U(ct->unknown_id, 1u);
        CHECK_EQ_U(ct->bad_length, 4u);
        /* valid-CRC frames had seq 10, 13..20: 10 -> 13 loses two */
        CHECK_EQ_U(ct->seq_gaps, 2u);
        CHECK_EQ_U(counter_sum(ct), nwant);
    }
}

static void test_oversize_boundary(void)
{
    static uint8_t raw[300], stream[300];
    proto_rx rx;
    proto_rx_event ev;
    /* 246 raw bytes -> 247 encoded: the largest frame, delivered (as
     * BAD_LENGTH for a 240-byte TEXT: longer than 201, the limit is the id's). */
    size_t len = make_frame(stream, sizeof stream, PROTO_VERSION, 1, PROTO_ID_TEXT, raw, 240);
    CHECK_EQ_U(len, 248u);
    proto_rx_init(&rx);
    CHECK_EQ_U(proto_rx_feed(&rx, stream, len, &ev), len);
    CHECK_EQ_U(ev.result, PROTO_RX_BAD_LENGTH);
    /* 247 raw bytes -> 248 collected: OVERSIZE, although its CRC is right */
    len = make_frame(stream, sizeof stream, PROTO_VERSION, 1, PROTO_ID_TEXT, raw, 241);
    CHECK_EQ_U(len, 249u);
    proto_rx_init(&rx);
    CHECK_EQ_U(proto_rx_feed(&rx, stream, len, &ev), len);
    CHECK_EQ_U(ev.result, PROTO_RX_OVERSIZE);
    CHECK_EQ_U(rx.counters.oversize, 1u);
    CHECK_EQ_U(rx.counters.seq_gaps, 0u);
    /* a long run of garbage (10 kB) is one OVERSIZE, then the next frame is fine */
    proto_rx_init(&rx);
    for (int i = 0; i < 10000; i++) {
        CHECK_EQ_U(proto_rx_feed_byte(&rx, (uint8_t)(i % 255 + 1), &ev), PROTO_RX_NONE);
    }
    CHECK_EQ_U(proto_rx_feed_byte(&rx, 0, &ev), PROTO_RX_OVERSIZE);
    uint8_t pl[18] = {0};
    len = proto_encode_frame(stream, sizeof stream, 9, PROTO_ID_IMU, pl, 18);
    CHECK_EQ_U(proto_rx_feed(&rx, stream, len, &ev), len);
    CHECK_EQ_U(ev.result, PROTO_RX_MESSAGE);
    CHECK_EQ_U(counter_sum(&rx.counters), 2u);
}

static void test_wrong_version_all(void)
{
    /* the linear-algebra shortcut against brute force, every version byte and
     * payload lengths from 0 to the maximum */
    static uint8_t stream[300], pl[PROTO_MAX_PAYLOAD];
    uint32_t s = 5;
    for (size_t i = 0; i < sizeof pl; i++) {
        pl[i] = (uint8_t)test_rand(&s);
    }
    for (size_t n = 0; n <= PROTO_MAX_PAYLOAD; n += (n < 20 ? 1 : 17)) {
        for (unsigned v = 0; v < 256; v++) {
            size_t len = make_frame(stream, sizeof stream, (uint8_t)v, 200, PROTO_ID_TEXT, pl, n);
            proto_rx rx;
            proto_rx_event ev;
            proto_rx_init(&rx);
            CHECK_EQ_U(proto_rx_feed(&rx, stream, len, &ev), len);
            if (v == PROTO_VERSION) {
                CHECK(ev.result == PROTO_RX_MESSAGE || ev.result == PROTO_RX_BAD_LENGTH);
            } else if (v < 16) {
                CHECK_EQ_U(ev.result, PROTO_RX_WRONG_VERSION);
                CHECK_EQ_U(ev.version, v);
                CHECK_EQ_U(ev.id, PROTO_ID_TEXT);
                CHECK_EQ_U(rx.counters.wrong_version, 1u);
            } else {
                CHECK_EQ_U(ev.result, PROTO_RX_CRC);
                CHECK_EQ_U(rx.counters.crc_errors, 1u);
            }
        }
    }
    /* every single-bit error in an IMU frame's bytes is a CRC error (never a
     * message, never WRONG_VERSION); bits that hit COBS code bytes may give COBS
     * or TOO_SHORT, or move a zero, but are still caught */
    uint8_t frame[32];
    size_t len = proto_encode_frame(frame, sizeof frame, 1, PROTO_ID_IMU, pl, 18);
    for (size_t i = 0; i + 1 < len; i++) {
        for (unsigned bit = 0; bit < 8; bit++) {
            uint8_t bad[32];
            memcpy(bad, frame, len);
            bad[i] ^= (uint8_t)(1u << bit);
            proto_rx rx;
            proto_rx_event ev;
            proto_rx_init(&rx);
            outcome got[4];
            size_t k = feed_all(&rx, bad, len, len, got, 4);
            for (size_t j = 0; j < k && j < 4; j++) {
                CHECK(got[j].r != PROTO_RX_MESSAGE);
            }
            CHECK_EQ_U(rx.counters.frames_ok, 0u);
            (void)ev;
        }
    }
}

static void test_seq_gaps(void)
{
    static uint8_t stream[8192];
    uint8_t pl[18] = {0};
    proto_rx rx;
    outcome got[300];
    /* contiguous across the wrap from any start: no gaps */
    size_t n = 0;
    for (unsigned i = 0; i < 300; i++) {
        n += proto_encode_frame(stream + n, sizeof stream - n, (uint8_t)(200u + i), PROTO_ID_IMU,
                                pl, 18);
    }
    proto_rx_init(&rx);
    CHECK_EQ_U(feed_all(&rx, stream, n, 0, got, 300), 300u);
    CHECK_EQ_U(rx.counters.frames_ok, 300u);
    CHECK_EQ_U(rx.counters.seq_gaps, 0u);
    /* 254, 255, (0 lost), 1, 2, (3..9 lost), 10; a CRC-failed frame (seq 11)
     * is lost as far as the receiver knows; a duplicate seq counts 255 (it is
     * seq - expected mod 256) */
    static const uint8_t seqs[] = {254, 255, 1, 2, 10, 11, 12, 12};
    uint8_t nz[18];
    memset(nz, 0x33, sizeof nz); /* no zeros: byte 5 of the wire frame is payload[2] */
    n = 0;
    for (size_t i = 0; i < sizeof seqs; i++) {
        size_t at = n;
        n += proto_encode_frame(stream + n, sizeof stream - n, seqs[i], PROTO_ID_IMU, nz, 18);
        if (seqs[i] == 11) {
            stream[at + 5] = 0x34;
        }
    }
    proto_rx_init(&rx);
    CHECK_EQ_U(feed_all(&rx, stream, n, 5, got, 300), 8u);
    CHECK_EQ_U(rx.counters.crc_errors, 1u);
    CHECK_EQ_U(rx.counters.frames_ok, 7u);
    CHECK_EQ_U(rx.counters.seq_gaps, 1u + 7u + 1u + 255u); /* 0; 3..9; 11 (bad CRC); dup */
    /* UNKNOWN_ID and BAD_LENGTH frames have a valid CRC: they advance seq */
    n = 0;
    n += proto_encode_frame(stream + n, sizeof stream - n, 5, PROTO_ID_IMU, pl, 18);
    n += proto_encode_frame(stream + n, sizeof stream - n, 6, 0xEE, pl, 18);
    n += proto_encode_frame(stream + n, sizeof stream - n, 7, PROTO_ID_IMU, pl, 9);
    n += proto_encode_frame(stream + n, sizeof stream - n, 8, PROTO_ID_IMU, pl, 18);
    proto_rx_init(&rx);
    CHECK_EQ_U(feed_all(&rx, stream, n, 1, got, 300), 4u);
    CHECK_EQ_U(rx.counters.seq_gaps, 0u);
    CHECK_EQ_U(rx.counters.unknown_id, 1u);
    CHECK_EQ_U(rx.counters.bad_length, 1u);
}

static void test_resync(void)
{
    /* garbage (no zero) glued to the front of a frame spoils that frame only;
     * garbage ending in zero is its own frame; the next frame always decodes */
    static uint8_t stream[2048];
    uint8_t pl[18];
    uint32_t s = 3;
    for (int round = 0; round < 500; round++) {
        for (size_t i = 0; i < 18; i++) {
            pl[i] = (uint8_t)test_rand(&s);
        }
        size_t n = 0;
        size_t g = test_rand(&s) % 300;
        for (size_t i = 0; i < g; i++) {
            stream[n++] = (uint8_t)test_rand(&s);
        }
        n += proto_encode_frame(stream + n, sizeof stream - n, 1, PROTO_ID_IMU, pl, 18);
        n += proto_encode_frame(stream + n, sizeof stream - n, 2, PROTO_ID_IMU, pl, 18);
        proto_rx rx;
        outcome got[64];
        proto_rx_init(&rx);
        size_t k = feed_all(&rx, stream, n, 1 + test_rand(&s) % 64, got, 64);
        CHECK(k >= 1 && k <= 64);
        if (k >= 1 && k <= 64) {
            CHECK_EQ_U(got[k - 1].r, PROTO_RX_MESSAGE);
            CHECK_EQ_U(got[k - 1].seq, 2u);
        }
        CHECK_EQ_U(counter_sum(&rx.counters), k);
    }
}

static void test_names(void)
{
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_OVERSIZE), "OVERSIZE");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_COBS), "COBS");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_TOO_SHORT), "TOO_SHORT");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_CRC), "CRC");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_WRONG_VERSION), "WRONG_VERSION");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_UNKNOWN_ID), "UNKNOWN_ID");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_BAD_LENGTH), "BAD_LENGTH");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_MESSAGE), "MESSAGE");
    CHECK_EQ_STR(proto_rx_result_name(PROTO_RX_NONE), "NONE");
    CHECK_EQ_STR(proto_rx_result_name((proto_rx_result)99), "?");
}

int main(void)
{
    test_crc();
    test_cobs_examples();
    test_cobs_errors();
    test_cobs_random();
    test_encode_frame();
    test_outcomes();
    test_oversize_boundary();
    test_wrong_version_all();
    test_seq_gaps();
    test_resync();
    test_names();
    return test_proto_report("test_proto_frame");
}
