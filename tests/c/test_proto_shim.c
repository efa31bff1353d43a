/* The C decoder behind one flat function, for the differential test against
 * the Python decoder (tests/c/test_proto_c_vs_python.py, through ctypes).
 * Built as a shared library by that test; not part of the firmware. */
#include <stdio.h>

#include "proto_frame.h"

/* Decodes data (fed in pieces of `chunk` bytes; 0: proto_rx_feed_byte) with a
 * fresh decoder and writes one line per outcome into out:
 *     MESSAGE seq=S <proto_format text>
 *     UNKNOWN_ID seq=S id=I | BAD_LENGTH seq=S id=I len=N
 *     WRONG_VERSION seq=S id=I version=V | OVERSIZE | COBS | TOO_SHORT | CRC
 * and the nine counters into counters[]. Returns the text length, or -1 if
 * out is too small. */
long proto_shim_decode(const uint8_t *data, size_t n, size_t chunk, char *out, size_t cap,
                       uint32_t counters[9]);

static int put_event(const proto_rx_event *ev, char *out, size_t cap, size_t *at)
{
    char line[2048];
    int k;
    switch (ev->result) {
    case PROTO_RX_MESSAGE: {
        proto_msg_t m;
        if (proto_unpack(ev->id, ev->payload, ev->len, &m) != PROTO_OK) {
            return -1;
        }
        k = snprintf(line, sizeof line, "MESSAGE seq=%u ", ev->seq);
        if (k < 0 || proto_format(ev->id, &m, line + k, sizeof line - (size_t)k) == 0) {
            return -1;
        }
        break;
    }
    case PROTO_RX_UNKNOWN_ID:
        snprintf(line, sizeof line, "UNKNOWN_ID seq=%u id=%u", ev->seq, ev->id);
        break;
    case PROTO_RX_BAD_LENGTH:
        snprintf(line, sizeof line, "BAD_LENGTH seq=%u id=%u len=%zu", ev->seq, ev->id, ev->len);
        break;
    case PROTO_RX_WRONG_VERSION:
        snprintf(line, sizeof line, "WRONG_VERSION seq=%u id=%u version=%u", ev->seq, ev->id,
                 ev->version);
        break;
    default:
        snprintf(line, sizeof line, "%s", proto_rx_result_name(ev->result));
        break;
    }
    k = snprintf(out + *at, cap - *at, "%s\n", line);
    if (k < 0 || (size_t)k >= cap - *at) {
        return -1;
    }
    *at += (size_t)k;
    return 0;
}

long proto_shim_decode(const uint8_t *data, size_t n, size_t chunk, char *out, size_t cap,
                       uint32_t counters[9])
{
    static proto_rx rx;
    proto_rx_init(&rx);
    size_t at = 0, pos = 0;
    if (cap == 0) {
        return -1;
    }
    out[0] = '\0';
    while (pos < n) {
        proto_rx_event ev;
        if (chunk == 0) {
            (void)proto_rx_feed_byte(&rx, data[pos], &ev);
            pos++;
        } else {
            size_t take = n - pos < chunk ? n - pos : chunk;
            pos += proto_rx_feed(&rx, data + pos, take, &ev);
        }
        if (ev.result != PROTO_RX_NONE && put_event(&ev, out, cap, &at) != 0) {
            return -1;
        }
    }
    const proto_rx_counters *c = &rx.counters;
    const uint32_t v[9] = {c->frames_ok, c->cobs_errors, c->too_short, c->oversize, c->crc_errors,
                           c->wrong_version, c->unknown_id, c->bad_length, c->seq_gaps};
    for (size_t i = 0; i < 9; i++) {
        counters[i] = v[i];
    }
    return (long)at;
}
