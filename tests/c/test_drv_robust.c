/* Robustness of the byte-stream drivers under ASan/UBSan: valid streams
 * with single-bit errors (each corrupted frame is rejected and counted,
 * every clean one still decodes), and long runs of random bytes (no crash,
 * bounded work per poll, and the parser recovers). Deterministic seed. */
#include <string.h>

#include "gps_ublox.h"
#include "host_port.h"
#include "rc_input.h"
#include "sonar_maxbotix.h"
#include "test_drv_util.h"

static uint32_t g_rng = 0x12345678u;

static uint32_t rnd(void)
{
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 17;
    g_rng ^= g_rng << 5;
    return g_rng;
}

/* Polls until the ring is empty, checking the per-poll bound. */
static int drain_polls(hp_stream_id id, bool (*poll)(void *dev, uint32_t now), void *dev, int *over)
{
    int samples = 0;
    for (int i = 0; i < 10000; i++) {
        uint64_t before = hp_stream_rx_taken(id);
        samples += poll(dev, hal_time_us()) ? 1 : 0;
        if (hp_stream_rx_taken(id) - before > CFG_DRV_MAX_BYTES_PER_POLL) {
            (*over)++;
        }
        hp_time_advance(100);
        if (hp_stream_rx_pending(id) == 0) {
            break;
        }
    }
    return samples;
}

static bool gps_poll_v(void *d, uint32_t now) { return gps_poll(d, now); }
static bool rc_poll_v(void *d, uint32_t now) { return rc_poll(d, now); }
static bool sonar_poll_v(void *d, uint32_t now) { return sonar_poll(d, now); }

static size_t nav_pvt(uint8_t *out, uint32_t itow)
{
    uint8_t p[92];
    for (size_t i = 0; i < sizeof p; i++) {
        p[i] = (uint8_t)rnd();
    }
    memcpy(p, &itow, 4);
    return gps_ubx_frame(1, 7, p, 92, out, 128);
}

static void test_gps_bit_errors(void)
{
    hp_power_on();
    static gps_dev d;
    gps_cfg c = {hp_stream(HP_STREAM_GPS), GPS_GEN_NONE, 0, 0, 0, 0};
    gps_init(&d, &c, 0);
    int clean = 0, flipped = 0, decoded = 0, over = 0;
    for (int k = 0; k < 2000; k++) {
        uint8_t f[128];
        size_t n = nav_pvt(f, (uint32_t)k);
        if (rnd() % 3 == 0) {
            size_t pos = 2 + rnd() % (n - 2); /* anywhere but the sync bytes */
            f[pos] ^= (uint8_t)(1u << (rnd() % 8));
            flipped++;
        } else {
            clean++;
        }
        hp_stream_inject(HP_STREAM_GPS, f, n);
        decoded += drain_polls(HP_STREAM_GPS, gps_poll_v, &d, &over);
    }
    CHECK_EQ(decoded, clean); /* Fletcher-8 catches every single-bit error */
    CHECK_EQ((int)(d.cnt.ubx_bad_checksum + d.cnt.ubx_bad_length), flipped);
    CHECK_EQ(over, 0);
    CHECK(flipped > 500);
}

static void test_gps_random_bytes(void)
{
    hp_power_on();
    static gps_dev d;
    gps_cfg c = {hp_stream(HP_STREAM_GPS), GPS_GEN_NONE, 0, 0, 0, 0};
    gps_init(&d, &c, 0);
    int over = 0;
    uint8_t buf[256];
    for (int k = 0; k < 2000; k++) { /* 512 KB of noise, sync bytes and '$' sprinkled in */
        for (size_t i = 0; i < sizeof buf; i++) {
            uint32_t r = rnd();
            buf[i] = (r & 0x300) == 0 ? (uint8_t)(0xB5 - (r & 1) * 0x53) : (r & 0xC00) == 0 ? '$' : (uint8_t)r;
        }
        hp_stream_inject(HP_STREAM_GPS, buf, sizeof buf);
        (void)drain_polls(HP_STREAM_GPS, gps_poll_v, &d, &over);
    }
    CHECK_EQ(over, 0);
    /* a pending frame can claim at most 1024 payload bytes: flush, then a
     * clean frame decodes */
    uint8_t z[1100];
    memset(z, 0, sizeof z);
    for (size_t i = 0; i < sizeof z; i += 256) {
        hp_stream_inject(HP_STREAM_GPS, z + i, sizeof z - i < 256 ? sizeof z - i : 256);
        (void)drain_polls(HP_STREAM_GPS, gps_poll_v, &d, &over);
    }
    uint8_t f[128];
    size_t n = nav_pvt(f, 4242);
    hp_stream_inject(HP_STREAM_GPS, f, n);
    CHECK_EQ(drain_polls(HP_STREAM_GPS, gps_poll_v, &d, &over), 1);
    CHECK_EQ(d.sample.itow_ms, 4242);
}

static void sbus_frame(uint8_t f[25])
{
    f[0] = 0x0F;
    for (int i = 1; i < 23; i++) {
        f[i] = (uint8_t)rnd();
    }
    f[23] = (uint8_t)(rnd() & 0x03); /* ch17/18 only: no lost/failsafe */
    f[24] = 0x00;
}

static void test_sbus_random_and_recovery(void)
{
    hp_power_on();
    static rc_dev d;
    rc_cfg c = {RC_PROTO_SBUS, hp_stream(HP_STREAM_RC), HAL_EDGES_PPM, 0};
    rc_init(&d, &c, 0);
    int over = 0;
    uint8_t noise[100];
    for (int k = 0; k < 3000; k++) {
        for (size_t i = 0; i < sizeof noise; i++) {
            uint32_t r = rnd();
            noise[i] = (r & 0x700) == 0 ? 0x0F : (uint8_t)r;
        }
        hp_stream_inject(HP_STREAM_RC, noise, 1 + rnd() % sizeof noise);
        (void)drain_polls(HP_STREAM_RC, rc_poll_v, &d, &over);
    }
    CHECK_EQ(over, 0);
    /* the line idles (gap), then real frames 7 ms apart all decode */
    hp_time_advance(5000);
    rc_poll(&d, hal_time_us());
    uint32_t frames = d.cnt.frames;
    int got = 0;
    for (int k = 0; k < 50; k++) {
        uint8_t f[25];
        sbus_frame(f);
        hp_stream_inject(HP_STREAM_RC, f, 25);
        got += drain_polls(HP_STREAM_RC, rc_poll_v, &d, &over);
        hp_time_advance(7000);
        rc_poll(&d, hal_time_us());
    }
    CHECK_EQ(got, 50);
    CHECK_EQ(d.cnt.frames - frames, 50);
    CHECK_EQ(d.sample.signal, RC_SIGNAL_OK);
}

static void test_sonar_random(void)
{
    hp_power_on();
    static sonar_dev d;
    sonar_cfg c = sonar_cfg_mb1240(hp_stream(HP_STREAM_SONAR), HAL_EDGES_SONAR_PW, HAL_PIN_COUNT);
    sonar_init(&d, &c, 0);
    int over = 0;
    static const char alphabet[] = "R0123456789\r\nRx";
    for (int k = 0; k < 5000; k++) {
        uint8_t b[32];
        for (size_t i = 0; i < sizeof b; i++) {
            b[i] = (uint8_t)alphabet[rnd() % (sizeof alphabet - 1)];
        }
        hp_stream_inject(HP_STREAM_SONAR, b, sizeof b);
        (void)drain_polls(HP_STREAM_SONAR, sonar_poll_v, &d, &over);
        if (d.sample.status == SONAR_OK) {
            CHECK(d.sample.distance_mm > 200 && d.sample.distance_mm < 7650);
        }
    }
    CHECK_EQ(over, 0);
    CHECK(d.cnt.readings > 100);
    CHECK(d.cnt.malformed > 100);
    hp_stream_inject(HP_STREAM_SONAR, (const uint8_t *)"\rR321\r", 6);
    (void)drain_polls(HP_STREAM_SONAR, sonar_poll_v, &d, &over);
    CHECK_EQ(d.sample.distance_mm, 3210);
}

int main(void)
{
    RUN(test_gps_bit_errors);
    RUN(test_gps_random_bytes);
    RUN(test_sbus_random_and_recovery);
    RUN(test_sonar_random);
    return test_summary("test_drv_robust");
}
