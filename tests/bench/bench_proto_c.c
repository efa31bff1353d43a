/* Benchmark body for tests/bench/bench_proto_c.py: decodes N IMU frames
 * (decode + unpack) with the rotorlink C decoder, inside bench_run(), which
 * callgrind measures alone (--toggle-collect=bench_run).
 *
 *     bench_proto_c chunk|byte N
 *
 * chunk: the stream is fed in 64-byte pieces (what a UART DMA ring hands
 * the main loop); byte: one proto_rx_feed_byte() call per byte. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto_frame.h"

static uint8_t *stream;
static size_t stream_len;

/* Plausible samples: a board at rest (1 g on z), sensor noise, so that as on
 * hardware most payloads contain zero bytes. */
static void make_stream(size_t n)
{
    stream = malloc(n * PROTO_FRAME_WIRE_SIZE(PROTO_LEN_IMU));
    if (stream == NULL) {
        exit(2);
    }
    uint32_t s = 1;
    for (size_t i = 0; i < n; i++) {
        s = s * 1103515245u + 12345u;
        int noise = (int)((s >> 16) % 17u) - 8;
        proto_imu_t m = {
            .t_us = (uint32_t)(1000u * i),
            .accel = {(int16_t)noise, (int16_t)(-noise / 2), (int16_t)(2048 + noise)},
            .gyro = {(int16_t)(noise / 3), (int16_t)noise, 0},
            .temp = (int16_t)(600 + noise / 4),
        };
        uint8_t payload[PROTO_LEN_IMU];
        size_t plen = proto_pack_imu(&m, payload);
        stream_len += proto_encode_frame(stream + stream_len, PROTO_FRAME_MAX_WIRE,
                                         (uint8_t)i, PROTO_ID_IMU, payload, plen);
    }
}

__attribute__((noinline)) uint64_t bench_run(int bytewise)
{
    static proto_rx rx;
    proto_rx_init(&rx);
    uint64_t sum = 0;
    proto_rx_event ev;
    if (bytewise) {
        for (size_t i = 0; i < stream_len; i++) {
            if (proto_rx_feed_byte(&rx, stream[i], &ev) == PROTO_RX_MESSAGE) {
                proto_imu_t m;
                if (proto_unpack_imu(ev.payload, ev.len, &m) == PROTO_OK) {
                    sum += (uint64_t)m.t_us + (uint64_t)(uint16_t)m.accel[2];
                }
            }
        }
    } else {
        size_t pos = 0;
        while (pos < stream_len) {
            size_t take = stream_len - pos < 64 ? stream_len - pos : 64;
            while (take > 0) {
                size_t used = proto_rx_feed(&rx, stream + pos, take, &ev);
                pos += used;
                take -= used;
                if (ev.result == PROTO_RX_MESSAGE) {
                    proto_imu_t m;
                    if (proto_unpack_imu(ev.payload, ev.len, &m) == PROTO_OK) {
                        sum += (uint64_t)m.t_us + (uint64_t)(uint16_t)m.accel[2];
                    }
                }
            }
        }
    }
    return (sum & 0xFFFFFFFFu) + ((uint64_t)rx.counters.frames_ok << 32);
}

int main(int argc, char **argv)
{
    if (argc != 3 || (strcmp(argv[1], "chunk") != 0 && strcmp(argv[1], "byte") != 0)) {
        fprintf(stderr, "usage: %s chunk|byte N\n", argv[0]);
        return 2;
    }
    size_t n = strtoul(argv[2], NULL, 10);
    make_stream(n);
    uint64_t r = bench_run(strcmp(argv[1], "byte") == 0);
    if ((r >> 32) != n) {
        fprintf(stderr, "decoded %llu of %zu frames\n", (unsigned long long)(r >> 32), n);
        return 1;
    }
    printf("frames=%zu bytes=%zu\n", n, stream_len);
    return 0;
}
