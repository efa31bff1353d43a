/* The MAVLink 2 peer of bench_proto_c_m4.c on the same bare-metal Cortex-M4
 * build: mavlink_parse_char() per byte plus the message's decode, for
 * HIGHRES_IMU (BENCH_HIGHRES=1) or SCALED_IMU (BENCH_HIGHRES=0) frames made
 * by mavgen's own pack functions. Instructions are counted between the
 * bench_mark() calls, as for rotorlink. */
#include <stdint.h>
#include <string.h>

#include "common/mavlink.h"

#define FRAMES_A 20u
#define FRAMES_B 120u

void bench_mark(void);

static uint8_t stream[FRAMES_B * MAVLINK_MAX_PACKET_LEN];
static size_t stream_len;
static size_t bytes_a;
static uint32_t frames_seen;
volatile uint32_t bench_sink;

static void make_stream(void)
{
    uint32_t s = 1;
    for (uint32_t i = 0; i < FRAMES_B; i++) {
        s = s * 1103515245u + 12345u;
        int noise = (int)((s >> 16) % 17u) - 8;
        mavlink_message_t msg;
#if BENCH_HIGHRES
        mavlink_msg_highres_imu_pack(1, 1, &msg, 1000u * i, (float)noise * 0.0048f,
                                     (float)-noise * 0.0024f, 9.80665f + (float)noise * 0.0048f,
                                     (float)noise * 0.0003f, (float)noise * 0.001f, 0.0f, 0, 0, 0,
                                     1013.25f, 0, 0, 25.0f + (float)noise * 0.002f, 0x1FF, 0);
#else
        mavlink_msg_scaled_imu_pack(1, 1, &msg, i, (int16_t)noise, (int16_t)(-noise / 2),
                                    (int16_t)(1000 + noise), (int16_t)(noise / 3), (int16_t)noise,
                                    0, 0, 0, 0, (int16_t)(2500 + noise));
#endif
        stream_len += mavlink_msg_to_send_buffer(stream + stream_len, &msg);
        if (i + 1 == FRAMES_A) {
            bytes_a = stream_len;
        }
    }
}

__attribute__((noinline)) static uint32_t bench_run(size_t bytes)
{
    static mavlink_message_t msg;
    static mavlink_status_t status;
    memset(&status, 0, sizeof status);
    uint32_t sum = 0;
    frames_seen = 0;
    for (size_t i = 0; i < bytes; i++) {
        if (mavlink_parse_char(MAVLINK_COMM_0, stream[i], &msg, &status)) {
            frames_seen++;
#if BENCH_HIGHRES
            mavlink_highres_imu_t m;
            mavlink_msg_highres_imu_decode(&msg, &m);
            sum += (uint32_t)m.time_usec;
#else
            mavlink_scaled_imu_t m;
            mavlink_msg_scaled_imu_decode(&msg, &m);
            sum += m.time_boot_ms + (uint16_t)m.zacc;
#endif
        }
    }
    return sum;
}

int main(void)
{
    make_stream();
    bench_mark();
    bench_sink = bench_run(bytes_a);
    bench_mark();
    bench_sink = bench_run(stream_len);
    bench_mark();
    return frames_seen == FRAMES_B ? 0 : 1;
}
