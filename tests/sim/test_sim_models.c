/*
 * Host unit tests of the emulator's device models (sim/models), under ASan
 * and UBSan: each model checked against its datasheet behaviour, and where
 * a real driver has a pure entry point (GPS parser, S.BUS decoder, HX711
 * sign extension) the model's output is fed to the real driver.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gps_ublox.h"
#include "hx711.h"
#include "hx711_chip.h"
#include "icm42688.h"
#include "maxsonar.h"
#include "rc_input.h"
#include "rc_rx.h"
#include "uart_wire.h"
#include "ublox.h"

static int failures;
#define CHECK(c)                                                                 \
    do {                                                                         \
        if (!(c)) {                                                              \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #c); \
            failures++;                                                          \
        }                                                                        \
    } while (0)

static uint8_t icm_read1(icm_model *m, uint64_t t, uint8_t reg)
{
    uint8_t tx[2] = {(uint8_t)(0x80u | reg), 0}, rx[2];
    icm_xfer(m, t, tx, rx, 2);
    return rx[1];
}

static void icm_write1(icm_model *m, uint64_t t, uint8_t reg, uint8_t v)
{
    uint8_t tx[2] = {reg, v}, rx[2];
    icm_xfer(m, t, tx, rx, 2);
}

static void test_icm42688(void)
{
    icm_model m;
    icm_init(&m, 1, 0.0, 0.0, 0.0, 0.0); /* no noise, no bias: exact counts */
    icm_power_on(&m, 0);
    CHECK(icm_read1(&m, 500, ICM_REG_WHO_AM_I) == 0x00); /* serial interface not up for 1 ms */
    CHECK(icm_read1(&m, 2000, ICM_REG_WHO_AM_I) == 0x47);
    icm_write1(&m, 2000, ICM_REG_WHO_AM_I, 0x12); /* read-only */
    CHECK(icm_read1(&m, 2000, ICM_REG_WHO_AM_I) == 0x47);
    /* sensors off: no ODR ticks, data reads -32768 */
    double f[3] = {0, 0, -9.80665}, w[3] = {0.1, 0, 0};
    uint64_t te;
    CHECK(icm_tick(&m, 100000, f, w, 25.0, &te) == 0);
    icm_write1(&m, 2000, ICM_REG_INT_SOURCE0, ICM_INT_SOURCE0_DRDY_INT1);
    icm_write1(&m, 2000, ICM_REG_GYRO_CONFIG0, 0x06);  /* +-2000 dps, 1 kHz */
    icm_write1(&m, 2000, ICM_REG_ACCEL_CONFIG0, 0x06); /* +-16 g, 1 kHz */
    icm_write1(&m, 2000, ICM_REG_PWR_MGMT0, 0x0F);     /* gyro and accel low-noise */
    int edges = 0;
    uint64_t last = 0;
    for (uint64_t t = 2000; t <= 52000; t += 250) {
        int r;
        while ((r = icm_tick(&m, t, f, w, 25.0, &te)) != 0) {
            CHECK(r == 1);
            if (edges > 0) {
                CHECK(te - last == 1000);
            }
            last = te;
            edges++;
        }
    }
    CHECK(edges == 50);
    CHECK(icm_read1(&m, 52000, ICM_REG_INT_STATUS) & ICM_INT_STATUS_DATA_RDY);
    CHECK((icm_read1(&m, 52000, ICM_REG_INT_STATUS) & ICM_INT_STATUS_DATA_RDY) == 0); /* cleared */
    uint8_t tx[15] = {0x80u | ICM_REG_TEMP_DATA1}, rx[15];
    icm_xfer(&m, 52000, tx, rx, 15);
    int16_t temp = (int16_t)(rx[1] << 8 | rx[2]);
    int16_t az = (int16_t)(rx[7] << 8 | rx[8]);
    int16_t gx = (int16_t)(rx[9] << 8 | rx[10]);
    CHECK(abs(temp) < 30);          /* 25 degC, 0.05 degC rms noise at 132.48 LSB/degC */
    CHECK(az == -2048);             /* -1 g at 2048 LSB/g */
    CHECK(gx == (int16_t)lrint(0.1 * 180.0 / 3.14159265358979323846 * 16.4)); /* after start-up */
    /* stuck: identical bursts; absent: zeros and no edges */
    m.stuck = true;
    for (uint64_t t = 52000; t <= 60000; t += 1000) {
        while (icm_tick(&m, t, w, f, 40.0, &te)) {
        }
    }
    uint8_t rx2[15];
    icm_xfer(&m, 60000, tx, rx2, 15);
    CHECK(memcmp(rx + 1, rx2 + 1, 14) == 0);
    m.stuck = false;
    m.absent = true;
    CHECK(icm_tick(&m, 70000, f, w, 25.0, &te) == 2);
    CHECK(icm_read1(&m, 70000, ICM_REG_WHO_AM_I) == 0x00);
    m.absent = false;
    /* soft reset restores defaults and stops the sensors */
    icm_write1(&m, 80000, ICM_REG_DEVICE_CONFIG, 0x01);
    CHECK(icm_read1(&m, 81500, ICM_REG_PWR_MGMT0) == 0x00);
    CHECK(icm_read1(&m, 81500, ICM_REG_INT_SOURCE0) == 0x10);
}

static void hx_clock(hx711_model *m, uint64_t *t, int pulses, uint32_t *word)
{
    *word = 0;
    for (int i = 0; i < pulses; i++) {
        hx711m_sck(m, *t, true);
        *t += 1;
        if (i < 24) {
            *word = (*word << 1) | (hx711m_dout(m, *t) ? 1u : 0u);
        }
        hx711m_sck(m, *t, false);
        *t += 1;
    }
}

static void test_hx711(void)
{
    hx711_model m;
    hx711m_init(&m, 1, 0, true, 0.0);
    m.counts = -12345.0;
    uint64_t t = 1000;
    CHECK(hx711m_dout(&m, t)); /* settling after power-up: not ready */
    t = 4u * 12500u + 10u;
    CHECK(!hx711m_dout(&m, t)); /* ready after 4 conversion periods (80 Hz) */
    uint32_t word;
    hx_clock(&m, &t, 25, &word);
    CHECK(hx711_sign_extend(word) == -12345); /* the real driver's sign extension */
    CHECK(hx711m_dout(&m, t));                /* high again until the next conversion */
    t += 12500;
    CHECK(!hx711m_dout(&m, t));
    /* 26 pulses: the next conversion is channel B at gain 32 */
    m.counts = 4000.0;
    hx_clock(&m, &t, 26, &word);
    t += 12500;
    hx_clock(&m, &t, 25, &word);
    CHECK(hx711_sign_extend(word) == 1000);
    /* PD_SCK high for more than 60 us: power down, DOUT high; low again resets */
    t += 12500;
    hx711m_sck(&m, t, true);
    t += 80;
    CHECK(hx711m_dout(&m, t));
    hx711m_sck(&m, t, false);
    CHECK(hx711m_dout(&m, t + 12500)); /* settling again */
    CHECK(!hx711m_dout(&m, t + 4u * 12500u + 1u));
    /* stuck not ready / absent */
    m.stuck_not_ready = true;
    t += 10u * 12500u;
    hx_clock(&m, &t, 25, &word);
    CHECK(hx711m_dout(&m, t + 30000));
    hx711_model none;
    hx711m_init(&none, 1, 1, false, 0.0);
    CHECK(hx711m_dout(&none, 1000000));
}

static void test_ublox_through_the_real_parser(void)
{
    ublox_model m;
    ublox_init(&m, 3, 0.0, 0.0, 0.0);
    /* enable NAV-PVT through CFG-VALSET, as the M10 driver does */
    uint8_t payload[4 + 5 + 6] = {0x00, 0x01, 0x00, 0x00};
    uint32_t key = 0x20910007u; /* CFG-MSGOUT-UBX_NAV_PVT_UART1 */
    memcpy(payload + 4, &key, 4);
    payload[8] = 1;
    uint32_t key2 = 0x30210001u; /* CFG-RATE-MEAS */
    memcpy(payload + 9, &key2, 4);
    payload[13] = 100;
    payload[14] = 0;
    uint8_t frame[64];
    size_t n = gps_ubx_frame(0x06, 0x8A, payload, sizeof payload, frame, sizeof frame);
    CHECK(n == 8 + sizeof payload);
    ublox_rx(&m, 1000, frame, n);
    CHECK(m.cfg_acked == 1 && m.pvt_rate == 1 && m.meas_ms == 100);
    ublox_truth tr = {.lat_deg = 31.2164742, .lon_deg = 121.5475685, .height_m = 12.0,
                      .vel_ned = {1.0, -2.0, 0.5}};
    ublox_tick(&m, 1500000, &tr);
    uint8_t buf[4096];
    size_t got = uart_wire_due(&m.out, 10000000, buf, sizeof buf);
    CHECK(got > 100);
    gps_dev d;
    gps_cfg cfg = {.uart = NULL, .generation = GPS_GEN_NONE};
    gps_init(&d, &cfg, 0);
    bool fresh = gps_feed(&d, buf, got, 1600000);
    CHECK(fresh);
    CHECK(d.cnt.ubx_bad_checksum == 0 && d.cnt.nmea_bad_checksum == 0);
    CHECK(d.cnt.nav_pvt > 0 && d.cnt.acks == 1);
    CHECK(d.sample.fix_type == 3 && d.sample.source == GPS_SRC_UBX);
    CHECK(abs(d.sample.lat - 312164742) <= 1 && abs(d.sample.lon - 1215475685) <= 1);
    CHECK(d.sample.vel_n == 1000 && d.sample.vel_e == -2000 && d.sample.vel_d == 500);
    CHECK(d.sample.height == 12000 && d.sample.year == 2026);
    /* broken checksums are counted by the driver */
    m.bad_checksum = true;
    ublox_tick(&m, 3000000, &tr);
    got = uart_wire_due(&m.out, 20000000, buf, sizeof buf);
    uint32_t before = d.cnt.ubx_bad_checksum + d.cnt.nmea_bad_checksum;
    gps_feed(&d, buf, got, 3100000);
    CHECK(d.cnt.ubx_bad_checksum + d.cnt.nmea_bad_checksum > before);
}

static void test_sbus_through_the_real_decoder(void)
{
    uint16_t us[RC_RX_CHANNELS];
    for (unsigned i = 0; i < RC_RX_CHANNELS; i++) {
        us[i] = (uint16_t)(1000 + 60 * i);
    }
    uint8_t f[25];
    rc_rx_sbus_encode(us, 0x08, f);
    uint16_t counts[RC_MAX_CHANNELS];
    uint8_t flags = 0;
    CHECK(rc_sbus_decode(f, counts, &flags));
    CHECK(flags == 0x08);
    for (unsigned i = 0; i < RC_RX_CHANNELS; i++) {
        CHECK(abs((int)rc_sbus_to_us(counts[i]) - (int)us[i]) <= 1);
    }
    /* frame timing: 25 bytes of 12 bits at 100000 baud = 3 ms on the wire */
    rc_rx_model m;
    rc_rx_init(&m, RC_RX_SBUS);
    rc_rx_tick(&m, 20000, NULL, NULL);
    uint8_t buf[64];
    CHECK(uart_wire_due(&m.out, 22990, buf, sizeof buf) < 25);
    CHECK(uart_wire_due(&m.out, 23000, buf, sizeof buf) > 0);
}

static uint64_t edge_t[8];
static int edge_rise[8];
static int edge_n;
static void edge_rec(void *ctx, uint64_t t, bool rising)
{
    (void)ctx;
    if (edge_n < 8) {
        edge_t[edge_n] = t;
        edge_rise[edge_n] = rising;
    }
    edge_n++;
}

static void test_maxsonar(void)
{
    maxsonar_model m;
    maxsonar_init(&m, 1, 0.0, true);
    edge_n = 0;
    maxsonar_tick(&m, 250000 + 200000, 1.20, edge_rec, NULL);
    CHECK(edge_n >= 2 && edge_rise[0] && !edge_rise[1]);
    CHECK(edge_t[1] - edge_t[0] == 120u * 58u);
    uint8_t buf[512];
    size_t n = uart_wire_due(&m.out, 10000000, buf, sizeof buf);
    CHECK(n >= 5 && memcmp(buf, "R120\r", 5) == 0);
    m.no_echo = true;
    maxsonar_tick(&m, 2000000, 1.20, edge_rec, NULL);
    n = uart_wire_due(&m.out, 20000000, buf, sizeof buf);
    CHECK(n >= 5 && memcmp(buf + n - 5, "R765\r", 5) == 0);
}

int main(void)
{
    test_icm42688();
    test_hx711();
    test_ublox_through_the_real_parser();
    test_sbus_through_the_real_decoder();
    test_maxsonar();
    if (failures) {
        fprintf(stderr, "test_sim_models: %d failure(s)\n", failures);
        return 1;
    }
    printf("test_sim_models: all passed\n");
    return 0;
}
