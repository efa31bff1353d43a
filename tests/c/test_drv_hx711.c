/* HX711 driver against a pin-level model of the chip on the host port's
 * GPIO callbacks: DOUT low when a conversion is ready, 24 bits MSB first on
 * the PD_SCK rising edges, the 25th pulse selecting channel A gain 128, and
 * power-down when PD_SCK stays high for more than 60 us. */
#include <string.h>

#include "host_port.h"
#include "hx711.h"
#include "test_drv_util.h"

typedef struct {
    bool ready;          /* a conversion waits to be read */
    bool never_ready;
    uint32_t value;      /* 24-bit two's complement */
    int pulses;          /* in the current read */
    bool sck;
    uint64_t t_rise;
    bool powered_down;
    uint64_t max_high_us;
    int reads_done;
    int bad_pulse_counts;
    int irq_violations;  /* a pulse's high phase outside a critical section */
} fake_hx;

static fake_hx g_hx[2];

static void hx_write(void *ctx, hal_pin pin, bool high, uint64_t t)
{
    fake_hx *f = ctx;
    (void)pin;
    if (high && !f->sck) {
        f->t_rise = t;
        if (hp_irq_depth() == 0) {
            f->irq_violations++;
        }
        if (f->ready && !f->powered_down) {
            f->pulses++;
        }
    } else if (!high && f->sck) {
        uint64_t h = t - f->t_rise;
        if (h > f->max_high_us) {
            f->max_high_us = h;
        }
        if (h > 60) {
            f->powered_down = true;
        }
        if (f->pulses >= 25) {
            if (f->pulses != 25) {
                f->bad_pulse_counts++;
            }
            f->ready = false;
            f->pulses = 0;
            f->reads_done++;
        }
    }
    f->sck = high;
}

static bool hx_read(void *ctx, hal_pin pin, uint64_t t)
{
    fake_hx *f = ctx;
    (void)pin;
    (void)t;
    if (f->powered_down || f->never_ready || !f->ready) {
        return true;
    }
    if (f->pulses == 0) {
        return false; /* conversion ready */
    }
    if (f->pulses <= 24) {
        /* after the n-th rising edge DOUT shows bit 24-n (MSB first) */
        return ((f->value >> (24 - f->pulses)) & 1u) != 0;
    }
    return true; /* 25th pulse: DOUT goes high */
}

static void attach(fake_hx *f, hal_pin sck, hal_pin dout)
{
    memset(f, 0, sizeof *f);
    hp_gpio_attach(sck, hx_write, NULL, f);
    hp_gpio_attach(dout, NULL, hx_read, f);
}

static hx711_dev g_d[2];

static void setup(void)
{
    hp_power_on();
    attach(&g_hx[0], HAL_PIN_HX711_0_SCK, HAL_PIN_HX711_0_DOUT);
    attach(&g_hx[1], HAL_PIN_HX711_1_SCK, HAL_PIN_HX711_1_DOUT);
    hx711_cfg c0 = {HAL_PIN_HX711_0_SCK, HAL_PIN_HX711_0_DOUT, 0.001f, 0};
    hx711_cfg c1 = {HAL_PIN_HX711_1_SCK, HAL_PIN_HX711_1_DOUT, -0.5f, 0};
    hx711_init(&g_d[0], &c0, hal_time_us());
    hx711_init(&g_d[1], &c1, hal_time_us());
}

static void convert(fake_hx *f, int32_t v)
{
    f->value = (uint32_t)v & 0xFFFFFFu;
    f->ready = true;
    f->pulses = 0;
}

static void test_sign_extend(void)
{
    CHECK_EQ(hx711_sign_extend(0x000001), 1);
    CHECK_EQ(hx711_sign_extend(0x7FFFFF), 8388607);
    CHECK_EQ(hx711_sign_extend(0x800000), -8388608);
    CHECK_EQ(hx711_sign_extend(0xFFFFFF), -1);
    CHECK_EQ(hx711_sign_extend(0xFF123456), 0x123456); /* only 24 bits count */
}

static void test_read_protocol(void)
{
    setup();
    CHECK(!hp_gpio_output(HAL_PIN_HX711_0_SCK)); /* init holds PD_SCK low */
    CHECK(!hx711_poll(&g_d[0], hal_time_us())); /* not ready: returns at once */
    CHECK_EQ(g_hx[0].reads_done, 0);
    convert(&g_hx[0], -123456);
    convert(&g_hx[1], 654321);
    hp_time_advance(12500);
    CHECK(hx711_poll(&g_d[0], hal_time_us()));
    CHECK(hx711_poll(&g_d[1], hal_time_us()));
    CHECK_EQ(g_d[0].sample.raw, -123456);
    CHECK_EQ(g_d[1].sample.raw, 654321);
    CHECK_EQ(g_hx[0].reads_done, 1);
    CHECK_EQ(g_hx[0].bad_pulse_counts, 0); /* exactly 25 pulses: channel A, gain 128 */
    CHECK(g_hx[0].max_high_us < 50);       /* PD_SCK high well under the power-down time */
    CHECK(!g_hx[0].powered_down);
    CHECK_EQ(g_hx[0].irq_violations, 0);
    CHECK_NEAR(g_d[0].sample.value, -123.456, 1e-3);
    CHECK_NEAR(g_d[1].sample.value, -327160.5, 0.5);
    CHECK_EQ(g_d[0].health, DRV_HEALTH_OK);
    CHECK(!hx711_poll(&g_d[0], hal_time_us())); /* DOUT high again after the read */
    CHECK(hp_delay_total_us() <= 2u * 2u * 25u); /* about 50 us of busy-wait per read */
}

static void test_tare_and_scale(void)
{
    setup();
    CHECK_EQ(hx711_tare(&g_d[0], 0), HAL_ERR_ARG);
    CHECK_EQ(hx711_tare(&g_d[0], 4), HAL_OK);
    CHECK(hx711_taring(&g_d[0]));
    int32_t v[4] = {1000, 1003, 998, 1002}; /* mean 1000.75 -> 1001 */
    for (int i = 0; i < 4; i++) {
        convert(&g_hx[0], v[i]);
        hp_time_advance(12500);
        CHECK(hx711_poll(&g_d[0], hal_time_us()));
    }
    CHECK(!hx711_taring(&g_d[0]));
    CHECK(g_d[0].sample.tared);
    CHECK_EQ(g_d[0].offset, 1001);
    convert(&g_hx[0], 11001);
    hp_time_advance(12500);
    CHECK(hx711_poll(&g_d[0], hal_time_us()));
    CHECK_NEAR(g_d[0].sample.value, 10.0, 1e-4); /* 10000 counts * 0.001 */
    hx711_set_scale(&g_d[0], 0.002f);
    convert(&g_hx[0], 11001);
    hp_time_advance(12500);
    CHECK(hx711_poll(&g_d[0], hal_time_us()));
    CHECK_NEAR(g_d[0].sample.value, 20.0, 1e-4);
    /* negative tare rounds symmetrically */
    CHECK_EQ(hx711_tare(&g_d[1], 2), HAL_OK);
    convert(&g_hx[1], -5);
    hp_time_advance(12500);
    hx711_poll(&g_d[1], hal_time_us());
    convert(&g_hx[1], -6);
    hp_time_advance(12500);
    hx711_poll(&g_d[1], hal_time_us());
    CHECK_EQ(g_d[1].offset, -6); /* -5.5 -> -6 */
}

static void test_never_ready_and_stale(void)
{
    setup();
    g_hx[0].never_ready = true;
    for (int i = 0; i < 60; i++) {
        hp_time_advance(10000);
        CHECK(!hx711_poll(&g_d[0], hal_time_us()));
    }
    CHECK_EQ(g_d[0].health, DRV_HEALTH_ABSENT); /* 600 ms > 500 ms, never a sample */
    CHECK_EQ(g_d[0].cnt.not_ready_timeouts, 1);
    CHECK_EQ(g_hx[0].reads_done, 0);
    CHECK(hp_delay_total_us() == 0); /* never waited */

    convert(&g_hx[1], 42);
    hp_time_advance(1000);
    CHECK(hx711_poll(&g_d[1], hal_time_us()));
    g_hx[1].never_ready = true;
    for (int i = 0; i < 60; i++) {
        hp_time_advance(10000);
        hx711_poll(&g_d[1], hal_time_us());
    }
    CHECK_EQ(g_d[1].health, DRV_HEALTH_STALE);
    CHECK(hx711_errors(&g_d[1]) >= 1);
}

static void test_stuck_and_saturated(void)
{
    setup();
    for (unsigned i = 0; i < CFG_HX711_STUCK_SAMPLES; i++) {
        convert(&g_hx[0], 0x7FFFFF);
        hp_time_advance(12500);
        hx711_poll(&g_d[0], hal_time_us());
    }
    CHECK_EQ(g_d[0].health, DRV_HEALTH_STUCK);
    CHECK_EQ(g_d[0].cnt.stuck, 1);
    CHECK_EQ(g_d[0].cnt.saturated, CFG_HX711_STUCK_SAMPLES);
    convert(&g_hx[0], 100);
    hp_time_advance(12500);
    hx711_poll(&g_d[0], hal_time_us());
    CHECK_EQ(g_d[0].health, DRV_HEALTH_OK);
}

int main(void)
{
    RUN(test_sign_extend);
    RUN(test_read_protocol);
    RUN(test_tare_and_scale);
    RUN(test_never_ready_and_stale);
    RUN(test_stuck_and_saturated);
    return test_summary("test_drv_hx711");
}
