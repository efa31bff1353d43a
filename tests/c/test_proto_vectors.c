/* Runs every golden vector (the JSON files in protocol/vectors/, converted to
 * build/proto/proto_vectors.h by tests/c/vectors_to_c.py) through the C
 * decoder, with a fresh decoder per vector, fed whole, in 7-byte chunks and
 * byte by byte (through both entry points),
 * and compares each outcome's canonical text and the nine counters exactly.
 * Each delivered message is also packed again and re-framed: the bytes must
 * be the frame's bytes on the wire. */
#include "proto_frame.h"
#include "proto_vectors.h"
#include "test_proto_util.h"

static const char *const counter_names[9] = {
    "frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
    "wrong_version", "unknown_id", "bad_length", "seq_gaps",
};

static void counters_array(const proto_rx_counters *c, uint32_t out[9])
{
    out[0] = c->frames_ok;
    out[1] = c->cobs_errors;
    out[2] = c->too_short;
    out[3] = c->oversize;
    out[4] = c->crc_errors;
    out[5] = c->wrong_version;
    out[6] = c->unknown_id;
    out[7] = c->bad_length;
    out[8] = c->seq_gaps;
}

/* The canonical text of one outcome (see tests/c/vectors_to_c.py). */
static void event_text(const proto_rx_event *ev, char *out, size_t cap)
{
    if (ev->result != PROTO_RX_MESSAGE) {
        snprintf(out, cap, "%s", proto_rx_result_name(ev->result));
        return;
    }
    proto_msg_t m;
    if (proto_unpack(ev->id, ev->payload, ev->len, &m) != PROTO_OK) {
        snprintf(out, cap, "MESSAGE id=%u: unpack failed", ev->id);
        return;
    }
    int k = snprintf(out, cap, "MESSAGE seq=%u ", ev->seq);
    if (k < 0 || (size_t)k >= cap || proto_format(ev->id, &m, out + k, cap - (size_t)k) == 0) {
        snprintf(out, cap, "MESSAGE id=%u: text does not fit", ev->id);
    }
}

/* Packs a delivered message again and frames it: must equal the wire bytes. */
static void check_reencode(const proto_vector_t *v, const proto_rx_event *ev, size_t start,
                           size_t end)
{
    proto_msg_t m;
    uint8_t payload[PROTO_MAX_PAYLOAD];
    uint8_t frame[PROTO_FRAME_MAX_WIRE];
    CHECK_EQ_U(proto_unpack(ev->id, ev->payload, ev->len, &m), PROTO_OK);
    size_t n = proto_pack(ev->id, &m, payload);
    CHECK_EQ_U(n, ev->len);
    size_t len = proto_encode_frame(frame, sizeof frame, ev->seq, ev->id, payload, n);
    /* the frame ends at `end` (its delimiter); it starts after the previous
     * zero, and any leading lone zeros before it are not part of it */
    while (start < end && v->stream[start] == 0) {
        start++;
    }
    CHECK_EQ_U(len, end - start);
    if (len == end - start) {
        CHECK_MEM(frame, v->stream + start, len);
    }
}

static unsigned run_vector(const proto_vector_t *v, size_t chunk)
{
    unsigned bad = 0;
    proto_rx rx;
    proto_rx_init(&rx);
    size_t pos = 0, frame_start = 0, k = 0;
    char got[4096];
    while (pos < v->stream_len) {
        size_t take = v->stream_len - pos < chunk ? v->stream_len - pos : chunk;
        proto_rx_event ev;
        size_t used;
        if (chunk == 0) {
            used = 1;
            (void)proto_rx_feed_byte(&rx, v->stream[pos], &ev);
        } else {
            used = proto_rx_feed(&rx, v->stream + pos, take, &ev);
        }
        pos += used;
        if (ev.result == PROTO_RX_NONE) {
            continue;
        }
        event_text(&ev, got, sizeof got);
        if (k >= v->n_events) {
            fprintf(stderr, "%s: %s (chunk %zu): unexpected extra outcome %zu: %s\n", v->file,
                    v->name, chunk, k, got);
            bad++;
        } else if (strcmp(got, v->events[k]) != 0) {
            fprintf(stderr, "%s: %s (chunk %zu): outcome %zu\n   got: %s\n  want: %s\n", v->file,
                    v->name, chunk, k, got, v->events[k]);
            bad++;
        }
        if (ev.result == PROTO_RX_MESSAGE) {
            check_reencode(v, &ev, frame_start, pos);
        }
        frame_start = pos;
        k++;
    }
    if (k < v->n_events) {
        fprintf(stderr, "%s: %s (chunk %zu): %zu outcomes, want %zu (first missing: %s)\n",
                v->file, v->name, chunk, k, v->n_events, v->events[k]);
        bad++;
    }
    uint32_t c[9];
    counters_array(&rx.counters, c);
    for (size_t i = 0; i < 9; i++) {
        if (c[i] != v->counters[i]) {
            fprintf(stderr, "%s: %s (chunk %zu): counter %s = %u, want %u\n", v->file, v->name,
                    chunk, counter_names[i], c[i], v->counters[i]);
            bad++;
        }
    }
    return bad;
}

int main(void)
{
    unsigned failed_vectors = 0;
    const char *reported = NULL; /* one hash complaint per file */
    for (size_t i = 0; i < PROTO_VECTOR_COUNT; i++) {
        const proto_vector_t *v = &proto_vectors[i];
        test_checks++;
        if (v->protocol_version != PROTO_VERSION || v->catalogue_hash != PROTO_CATALOGUE_HASH) {
            if (reported == NULL || strcmp(reported, v->file) != 0) {
                reported = v->file;
                fprintf(stderr, "%s: %s: vectors for protocol %u hash 0x%08x, the C codec is %u 0x%08x"
                            " (regenerate one of them)\n",
                    v->file, v->name, v->protocol_version, v->catalogue_hash, PROTO_VERSION,
                        PROTO_CATALOGUE_HASH);
            }
            test_failures++;
        }
        /* whole, one byte per proto_rx_feed(), proto_rx_feed_byte(), 7-byte chunks */
        unsigned bad = run_vector(v, v->stream_len ? v->stream_len : 1) + run_vector(v, 1) +
                       run_vector(v, 0) + run_vector(v, 7);
        test_checks++;
        if (bad) {
            test_failures++;
            failed_vectors++;
        }
    }
    printf("test_proto_vectors: %u vectors (first file %s), %u failed\n", PROTO_VECTOR_COUNT,
           proto_vectors[0].file, failed_vectors);
    return test_proto_report("test_proto_vectors");
}
