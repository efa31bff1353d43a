/* Thumb-2 instruction count of the decoder on the firmware's own target
 * (arm-none-eabi-gcc -mcpu=cortex-m4 -Os), run bare-metal on QEMU's
 * netduinoplus2 (STM32F405) in single-step mode by tests/bench/bench_proto_c.py,
 * which counts the instructions executed between calls of bench_mark().
 *
 * bench_run() decodes + unpacks FRAMES_A, then FRAMES_B IMU frames in 64-byte
 * chunks; the difference divided by FRAMES_B - FRAMES_A is the marginal cost
 * of one frame. Startup and exit (semihosting SYS_EXIT, so QEMU stops) are in
 * bench_proto_c_m4_start.c. */
#include <stdint.h>
#include <string.h>

#include "proto_frame.h"

#define FRAMES_A 20u
#define FRAMES_B 120u

static uint8_t stream[FRAMES_B * PROTO_FRAME_WIRE_SIZE(PROTO_LEN_IMU)];
static size_t stream_len;
static proto_rx rx;
volatile uint32_t bench_sink;

void bench_mark(void);

static void make_stream(void)
{
    uint32_t s = 1;
    for (size_t i = 0; i < FRAMES_B; i++) {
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
        stream_len += proto_encode_frame(stream + stream_len, PROTO_FRAME_MAX_WIRE, (uint8_t)i,
                                         PROTO_ID_IMU, payload, plen);
    }
}

__attribute__((noinline)) static uint32_t bench_run(size_t bytes)
{
    proto_rx_init(&rx);
    uint32_t sum = 0;
    size_t pos = 0;
    proto_rx_event ev;
    while (pos < bytes) {
        size_t take = bytes - pos < 64 ? bytes - pos : 64;
        while (take > 0) {
            size_t used = proto_rx_feed(&rx, stream + pos, take, &ev);
            pos += used;
            take -= used;
            if (ev.result == PROTO_RX_MESSAGE) {
                proto_imu_t m;
                if (proto_unpack_imu(ev.payload, ev.len, &m) == PROTO_OK) {
                    sum += m.t_us + (uint16_t)m.accel[2];
                }
            }
        }
    }
    return sum + rx.counters.frames_ok;
}

int main(void)
{
    make_stream();
    size_t bytes_a = FRAMES_A * PROTO_FRAME_WIRE_SIZE(PROTO_LEN_IMU);
    bench_mark();
    bench_sink = bench_run(bytes_a);
    bench_mark();
    bench_sink = bench_run(stream_len);
    bench_mark();
    return rx.counters.frames_ok == FRAMES_B ? 0 : 1;
}
