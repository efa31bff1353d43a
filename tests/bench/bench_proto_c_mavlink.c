/* The peer for tests/bench/bench_proto_c.py: MAVLink 2's generated C parser
 * (pymavlink mavgen, common dialect) on N HIGHRES_IMU or SCALED_IMU frames,
 * mavlink_parse_char() per byte plus the message's decode, measured in
 * bench_run() as for rotorlink.
 *
 *     bench_proto_c_mavlink highres|scaled N */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "common/mavlink.h"

static uint8_t *stream;
static size_t stream_len;

static void make_stream(size_t n, int highres)
{
    stream = malloc(n * MAVLINK_MAX_PACKET_LEN);
    if (stream == NULL) {
        exit(2);
    }
    uint32_t s = 1;
    for (size_t i = 0; i < n; i++) {
        s = s * 1103515245u + 12345u;
        int noise = (int)((s >> 16) % 17u) - 8;
        mavlink_message_t msg;
        if (highres) {
            mavlink_msg_highres_imu_pack(1, 1, &msg, 1000u * i, noise * 0.0048f,
                                         -noise * 0.0024f, 9.80665f + noise * 0.0048f,
                                         noise * 0.0003f, noise * 0.001f, 0.0f, 0, 0, 0,
                                         1013.25f, 0, 0, 25.0f + noise * 0.002f, 0x1FF, 0);
        } else {
            mavlink_msg_scaled_imu_pack(1, 1, &msg, (uint32_t)i, (int16_t)noise,
                                        (int16_t)(-noise / 2), (int16_t)(1000 + noise),
                                        (int16_t)(noise / 3), (int16_t)noise, 0, 0, 0, 0,
                                        (int16_t)(2500 + noise));
        }
        stream_len += mavlink_msg_to_send_buffer(stream + stream_len, &msg);
    }
}

__attribute__((noinline)) uint64_t bench_run(int highres)
{
    mavlink_message_t msg;
    mavlink_status_t status;
    memset(&status, 0, sizeof status);
    uint64_t sum = 0, frames = 0;
    for (size_t i = 0; i < stream_len; i++) {
        if (mavlink_parse_char(MAVLINK_COMM_0, stream[i], &msg, &status)) {
            frames++;
            if (highres) {
                mavlink_highres_imu_t m;
                mavlink_msg_highres_imu_decode(&msg, &m);
                sum += m.time_usec;
            } else {
                mavlink_scaled_imu_t m;
                mavlink_msg_scaled_imu_decode(&msg, &m);
                sum += m.time_boot_ms + (uint16_t)m.zacc;
            }
        }
    }
    return (sum & 0xFFFFFFFFu) + (frames << 32);
}

int main(int argc, char **argv)
{
    if (argc != 3 || (strcmp(argv[1], "highres") != 0 && strcmp(argv[1], "scaled") != 0)) {
        fprintf(stderr, "usage: %s highres|scaled N\n", argv[0]);
        return 2;
    }
    size_t n = strtoul(argv[2], NULL, 10);
    int highres = strcmp(argv[1], "highres") == 0;
    make_stream(n, highres);
    uint64_t r = bench_run(highres);
    if ((r >> 32) != n) {
        fprintf(stderr, "decoded %llu of %zu frames\n", (unsigned long long)(r >> 32), n);
        return 1;
    }
    printf("frames=%zu bytes=%zu\n", n, stream_len);
    return 0;
}
