/* libFuzzer target for the byte-stream drivers (u-blox UBX/NMEA, S.BUS,
 * MaxBotix serial) and the edge-driven ones (PPM, RPM, sonar pulse width),
 * through the real host port. Input: a selector byte, then records of
 * (delay byte, length byte, bytes) for streams or (delay, level) pairs for
 * edges. Invariants on every sample are checked; ASan/UBSan catch the rest.
 *
 *   make fuzz-drivers              (libFuzzer, 60 s; FUZZ_DRV_SECONDS=N)
 *   make fuzz-drivers-smoke        (libFuzzer, 5 s, part of make test-c)
 * Built without RL_LIBFUZZER (as a C_TESTS unit test under gcc ASan/UBSan)
 * it replays 3000 deterministic pseudo-random inputs through the same entry. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "gps_ublox.h"
#include "host_port.h"
#include "rc_input.h"
#include "rpm.h"
#include "sonar_maxbotix.h"

static gps_dev g_gps;
static rc_dev g_rc;
static sonar_dev g_sonar;
static rpm_dev g_rpm;

#define REQUIRE(c)   \
    do {             \
        if (!(c)) {  \
            abort(); \
        }            \
    } while (0)

static void check_samples(void)
{
    REQUIRE(g_gps.sample.fix_type <= 5u);
    REQUIRE(g_gps.sample.source <= 1u);
    REQUIRE(g_gps.nmea_n <= CFG_GPS_NMEA_MAX);
    REQUIRE(g_gps.frame_n <= sizeof g_gps.frame);
    /* the rescan never needs more than a frame and its checksum */
    REQUIRE(g_gps.rs_p <= g_gps.rs_n && g_gps.rs_n < sizeof g_gps.rescan);
    REQUIRE(g_gps.in_p <= g_gps.in_n && g_gps.in_n <= sizeof g_gps.in);
    REQUIRE(g_rc.sample.count <= RC_MAX_CHANNELS);
    REQUIRE(g_rc.sample.signal <= 3u);
    REQUIRE(g_rc.sbus_n < RC_SBUS_FRAME_LEN);
    for (unsigned i = 0; i < g_rc.sample.count; i++) {
        REQUIRE(g_rc.sample.channels[i] >= 800u || g_rc.sample.protocol == RC_PROTO_SBUS);
        REQUIRE(g_rc.sample.channels[i] <= 2200u || g_rc.sample.protocol == RC_PROTO_SBUS);
        REQUIRE(g_rc.sample.channels[i] >= 880u || g_rc.sample.protocol == RC_PROTO_PPM);
        REQUIRE(g_rc.sample.channels[i] <= 2160u || g_rc.sample.protocol == RC_PROTO_PPM);
    }
    REQUIRE(g_sonar.sample.status <= 4u);
    REQUIRE(g_sonar.line_n <= 3u);
    REQUIRE(!(g_rpm.sample.rpm < 0.0f));
    REQUIRE(!g_rpm.sample.stale || g_rpm.sample.rpm == 0.0f);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) {
        return 0;
    }
    hp_power_on();
    uint8_t sel = data[0] % 6u;
    gps_cfg gc = {hp_stream(HP_STREAM_GPS), (gps_generation)(data[0] / 6u % 3u), 0, 0, 0, 0};
    gps_init(&g_gps, &gc, 0);
    rc_cfg rcc = {sel == 3 ? RC_PROTO_PPM : RC_PROTO_SBUS, hp_stream(HP_STREAM_RC), HAL_EDGES_PPM, 0};
    rc_init(&g_rc, &rcc, 0);
    sonar_cfg sc = sonar_cfg_mb1240(hp_stream(HP_STREAM_SONAR), HAL_EDGES_SONAR_PW, HAL_PIN_COUNT);
    sc.mode = SONAR_MODE_BOTH;
    sonar_init(&g_sonar, &sc, 0);
    rpm_cfg pc = {HAL_EDGES_RPM0, (uint8_t)(1u + data[0] % 4u), 0, 0};
    rpm_init(&g_rpm, &pc, 0);
    size_t i = 1;
    uint32_t t = 0;
    while (i + 1 < size) {
        uint32_t dt = (uint32_t)data[i++] * 37u;
        t += dt;
        hp_time_set(t);
        if (sel <= 2) { /* streams: GPS, S.BUS, sonar */
            size_t n = data[i++];
            if (n > size - i) {
                n = size - i;
            }
            hp_stream_id id = sel == 0 ? HP_STREAM_GPS : sel == 1 ? HP_STREAM_RC : HP_STREAM_SONAR;
            hp_stream_inject(id, data + i, n);
            i += n;
        } else { /* edges: PPM, sonar pulse width, RPM */
            hal_edges_id id = sel == 3 ? HAL_EDGES_PPM : sel == 4 ? HAL_EDGES_SONAR_PW : HAL_EDGES_RPM0;
            hp_edge_push(id, t, (data[i++] & 1u) != 0);
        }
        (void)gps_poll(&g_gps, t);
        (void)rc_poll(&g_rc, t);
        (void)sonar_poll(&g_sonar, t);
        (void)rpm_poll(&g_rpm, t);
        check_samples();
    }
    return 0;
}

#ifndef RL_LIBFUZZER
#include <stdio.h>

int main(void)
{
    static uint8_t buf[1024];
    uint32_t x = 0xC0FFEEu;
    for (int k = 0; k < 3000; k++) {
        size_t n = 1u + (size_t)(k * 7919) % sizeof buf;
        for (size_t i = 0; i < n; i++) {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            buf[i] = (uint8_t)x;
            /* sprinkle the bytes the parsers look for */
            if ((x & 0x1F00u) == 0) {
                static const uint8_t keys[] = {0xB5, 0x62, '$', '*', '\r', 'R', 0x0F, 0x00};
                buf[i] = keys[(x >> 16) & 7u];
            }
        }
        buf[0] = (uint8_t)k;
        (void)LLVMFuzzerTestOneInput(buf, n);
    }
    printf("test_drv_fuzz: 3000 inputs, invariants held\n");
    return 0;
}
#endif
