/*
 * libFuzzer target for the streaming frame decoder (board/core/proto_frame.c)
 * and the generated codec. Build and run: `make fuzz-proto-smoke` (15 s,
 * fixed seed) or `make fuzz FUZZ_SECONDS=600`.
 *
 * Input: one mode byte, then
 *   mode bit 0 = 0: the rest is a raw byte stream;
 *   mode bit 0 = 1: the rest is a list of frame recipes
 *       [flags, seq, id, len, payload[len % 241]...] that are turned into
 *       valid frames (proto_encode_frame) and then optionally damaged
 *       (flags & 3: 1 flip a bit, 2 other version byte, 3 drop a byte), so
 *       the deep paths (CRC ok, UNKNOWN_ID, BAD_LENGTH, MESSAGE) are reached.
 *   mode >> 1 selects the chunk size the stream is fed in (1..128); the
 *   stream is also fed one byte at a time, through proto_rx_feed() with
 *   n = 1 or (mode bit 7) through proto_rx_feed_byte().
 *
 * Invariants checked (abort on violation, so libFuzzer reports it):
 *  - ASan/UBSan: no out-of-bounds access, no undefined behaviour;
 *  - chunked feeding and byte-by-byte feeding (both entry points) give the
 *    same outcomes and counters;
 *  - every outcome matches a reference model of SPEC.md 2 written here
 *    independently (split on 0x00, proto_cobs_decode, brute-force CRC over
 *    the version bytes 0..15, the message table), and so do all nine counters;
 *  - the counters (but seq_gaps) add up to the non-empty frames seen;
 *  - a delivered message unpacks, packs back to the same payload, and
 *    re-encodes to exactly the frame's bytes on the wire.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto_frame.h"

#define STREAM_MAX 65536u
#define MAX_OUTCOMES 8192u

typedef struct {
    proto_rx_result r;
    uint8_t seq, id, version;
    size_t len;
    size_t end; /* stream offset just past the delimiter */
} outcome;

static uint8_t stream[STREAM_MAX];
static outcome out_a[MAX_OUTCOMES], out_b[MAX_OUTCOMES];

#define REQUIRE(cond)                                                              \
    do {                                                                           \
        if (!(cond)) {                                                             \
            fprintf(stderr, "fuzz_proto_rx: invariant failed: %s (line %d)\n", #cond, \
                    __LINE__);                                                     \
            abort();                                                               \
        }                                                                          \
    } while (0)

static size_t build_recipes(const uint8_t *d, size_t n)
{
    size_t pos = 0, len = 0;
    while (pos + 4 <= n && len + PROTO_FRAME_MAX_WIRE + 1 <= STREAM_MAX) {
        uint8_t flags = d[pos], seq = d[pos + 1], id = d[pos + 2];
        size_t plen = d[pos + 3] % (PROTO_MAX_PAYLOAD + 1u);
        pos += 4;
        if (plen > n - pos) {
            plen = n - pos;
        }
        const uint8_t *payload = d + pos;
        pos += plen;
        uint8_t *f = stream + len;
        size_t flen;
        if ((flags & 3u) == 2u) {
            /* a valid frame of another version byte: raw build */
            uint8_t raw[PROTO_FRAME_MAX_RAW];
            uint8_t version = (uint8_t)(flags >> 2);
            raw[0] = seq;
            raw[1] = id;
            memcpy(raw + 2, payload, plen);
            uint32_t crc = proto_crc32(proto_crc32(0, &version, 1), raw, plen + 2);
            for (int k = 0; k < 4; k++) {
                raw[plen + 2 + (size_t)k] = (uint8_t)(crc >> (8 * k));
            }
            flen = proto_cobs_encode(raw, plen + 6, f, STREAM_MAX - len);
            REQUIRE(flen == plen + 7);
            f[flen++] = 0;
        } else {
            flen = proto_encode_frame(f, STREAM_MAX - len, seq, id, payload, plen);
            REQUIRE(flen == PROTO_FRAME_WIRE_SIZE(plen));
            if ((flags & 3u) == 1u) {
                f[(flags >> 2) % (flen - 1)] ^= (uint8_t)(1u << (seq & 7u));
            } else if ((flags & 3u) == 3u) {
                size_t at = (flags >> 2) % (flen - 1);
                memmove(f + at, f + at + 1, flen - at - 1);
                flen--;
            }
        }
        len += flen;
        if (flags & 0x80u) {
            stream[len++] = 0; /* a lone delimiter between frames */
        }
    }
    return len;
}

static size_t run(const uint8_t *s, size_t n, size_t chunk, outcome *out, proto_rx *rx)
{
    proto_rx_init(rx);
    size_t count = 0, pos = 0;
    while (pos < n) {
        size_t take = n - pos < chunk ? n - pos : chunk;
        proto_rx_event ev;
        size_t used;
        if (chunk == 0) { /* proto_rx_feed_byte, its own implementation */
            take = used = 1;
            REQUIRE(proto_rx_feed_byte(rx, s[pos], &ev) == ev.result);
        } else {
            used = proto_rx_feed(rx, s + pos, take, &ev);
        }
        REQUIRE(used >= 1 && used <= take);
        pos += used;
        if (ev.result == PROTO_RX_NONE) {
            REQUIRE(used == take);
            continue;
        }
        REQUIRE(s[pos - 1] == 0);
        REQUIRE(count < MAX_OUTCOMES);
        out[count] = (outcome){ev.result, ev.seq, ev.id, ev.version, ev.len, pos};
        if (ev.result == PROTO_RX_MESSAGE) {
            REQUIRE(ev.payload != NULL);
            proto_msg_t m;
            uint8_t again[PROTO_MAX_PAYLOAD];
            REQUIRE(proto_unpack(ev.id, ev.payload, ev.len, &m) == PROTO_OK);
            REQUIRE(proto_pack(ev.id, &m, again) == ev.len);
            REQUIRE(memcmp(again, ev.payload, ev.len) == 0);
            char text[4096];
            REQUIRE(proto_format(ev.id, &m, text, sizeof text) > 0);
            uint8_t frame[PROTO_FRAME_MAX_WIRE];
            size_t flen = proto_encode_frame(frame, sizeof frame, ev.seq, ev.id, again, ev.len);
            REQUIRE(flen > 0 && flen <= pos);
            REQUIRE(memcmp(frame, s + pos - flen, flen) == 0);
            REQUIRE(pos == flen || s[pos - flen - 1] == 0);
        }
        count++;
    }
    return count;
}

/* The reference model: SPEC.md 2 read literally, one frame at a time. */
static size_t reference(const uint8_t *s, size_t n, outcome *out, proto_rx_counters *c)
{
    memset(c, 0, sizeof *c);
    size_t count = 0, start = 0;
    int have_seq = 0;
    uint8_t expected = 0;
    for (size_t i = 0; i < n; i++) {
        if (s[i] != 0) {
            continue;
        }
        size_t flen = i - start;
        const uint8_t *f = s + start;
        start = i + 1;
        if (flen == 0) {
            continue;
        }
        outcome o = {PROTO_RX_NONE, 0, 0, 0, 0, i + 1};
        uint8_t raw[PROTO_FRAME_MAX_COLLECT];
        size_t rlen = 0;
        if (flen > 247) {
            o.r = PROTO_RX_OVERSIZE;
            c->oversize++;
        } else if (!proto_cobs_decode(f, flen, raw, sizeof raw, &rlen)) {
            o.r = PROTO_RX_COBS;
            c->cobs_errors++;
        } else if (rlen < 6) {
            o.r = PROTO_RX_TOO_SHORT;
            c->too_short++;
        } else {
            size_t body = rlen - 4;
            uint32_t got = (uint32_t)raw[body] | (uint32_t)raw[body + 1] << 8 |
                           (uint32_t)raw[body + 2] << 16 | (uint32_t)raw[body + 3] << 24;
            int match = -1;
            for (unsigned v = 0; v < 16; v++) {
                uint8_t vb = (uint8_t)v;
                if (proto_crc32(proto_crc32(0, &vb, 1), raw, body) == got) {
                    if (match < 0 || v == PROTO_VERSION) {
                        match = (int)v;
                    }
                }
            }
            if (match != (int)PROTO_VERSION) {
                if (match >= 0) {
                    o.r = PROTO_RX_WRONG_VERSION;
                    o.seq = raw[0];
                    o.id = raw[1];
                    o.version = (uint8_t)match;
                    c->wrong_version++;
                } else {
                    o.r = PROTO_RX_CRC;
                    c->crc_errors++;
                }
            } else {
                o.seq = raw[0];
                o.id = raw[1];
                if (have_seq) {
                    c->seq_gaps += (uint32_t)((o.seq - expected) & 0xFF);
                }
                have_seq = 1;
                expected = (uint8_t)(o.seq + 1);
                const proto_msg_info_t *info = proto_msg_info(o.id);
                size_t plen = body - 2;
                if (info == NULL) {
                    o.r = PROTO_RX_UNKNOWN_ID;
                    c->unknown_id++;
                } else {
                    o.len = plen;
                    if (plen < info->fixed_size || plen > (size_t)info->fixed_size + info->max_tail) {
                        o.r = PROTO_RX_BAD_LENGTH;
                        c->bad_length++;
                    } else {
                        o.r = PROTO_RX_MESSAGE;
                        c->frames_ok++;
                    }
                }
            }
        }
        REQUIRE(count < MAX_OUTCOMES);
        out[count++] = o;
    }
    return count;
}

static outcome out_ref[MAX_OUTCOMES];

/* COBS on its own: any input round-trips through the encoder, the encoding
 * has no zero and the canonical size; decoding arbitrary bytes never writes
 * past cap and, when it succeeds, re-encodes to the same bytes unless the
 * input was a non-canonical form (a trailing empty block after 0xFF). */
static void check_cobs(const uint8_t *d, size_t n)
{
    static uint8_t enc[STREAM_MAX + STREAM_MAX / 254 + 2], dec[STREAM_MAX];
    if (n > STREAM_MAX) {
        n = STREAM_MAX;
    }
    size_t e = proto_cobs_encode(d, n, enc, sizeof enc);
    REQUIRE(e >= n + 1 && e <= PROTO_COBS_MAX_ENCODED(n));
    REQUIRE(memchr(enc, 0, e) == NULL);
    size_t got = 0;
    REQUIRE(proto_cobs_decode(enc, e, dec, sizeof dec, &got));
    REQUIRE(got == n && (n == 0 || memcmp(dec, d, n) == 0));
    size_t cap = n / 2;
    if (n > 0 && proto_cobs_decode(d, n, dec, cap, &got)) {
        REQUIRE(got <= cap);
        size_t e2 = proto_cobs_encode(dec, got, enc, sizeof enc);
        REQUIRE(e2 <= n);
        REQUIRE(e2 == n ? memcmp(enc, d, n) == 0 : e2 + 1 == n && d[n - 1] == 0x01);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size == 0) {
        return 0;
    }
    uint8_t mode = data[0];
    const uint8_t *s;
    size_t n;
    if (mode & 1u) {
        n = build_recipes(data + 1, size - 1);
        s = stream;
    } else {
        s = data + 1;
        n = size - 1;
        check_cobs(s, n);
    }
    size_t chunk = (size_t)(mode >> 1) + 1u;
    proto_rx a, b;
    size_t na = run(s, n, chunk, out_a, &a);
    size_t nb = run(s, n, (mode & 0x80u) ? 0 : 1, out_b, &b);
    REQUIRE(na == nb);
    REQUIRE(memcmp(&a.counters, &b.counters, sizeof a.counters) == 0);
    proto_rx_counters rc;
    size_t nr = reference(s, n, out_ref, &rc);
    REQUIRE(na == nr);
    for (size_t i = 0; i < na; i++) {
        REQUIRE(out_a[i].r == out_b[i].r && out_a[i].end == out_b[i].end);
        REQUIRE(out_a[i].r == out_ref[i].r);
        REQUIRE(out_a[i].end == out_ref[i].end);
        REQUIRE(out_a[i].seq == out_ref[i].seq && out_a[i].id == out_ref[i].id);
        REQUIRE(out_a[i].version == out_ref[i].version);
        if (out_a[i].r == PROTO_RX_MESSAGE || out_a[i].r == PROTO_RX_BAD_LENGTH) {
            REQUIRE(out_a[i].len == out_ref[i].len);
        }
    }
    REQUIRE(memcmp(&a.counters, &rc, sizeof rc) == 0);
    const proto_rx_counters *c = &a.counters;
    REQUIRE(c->frames_ok + c->cobs_errors + c->too_short + c->oversize + c->crc_errors +
                c->wrong_version + c->unknown_id + c->bad_length ==
            na);
    return 0;
}
