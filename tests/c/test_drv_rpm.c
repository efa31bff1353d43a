/* RPM capture: pulse trains at known speeds, pulses per revolution,
 * glitches, stopping (stale), and queue overruns. */
#include "host_port.h"
#include "rpm.h"
#include "test_drv_util.h"

static rpm_dev g_r[2];
static uint32_t g_t;
static double g_next[2];

static void setup(uint8_t ppr0, uint8_t ppr1)
{
    hp_power_on();
    rpm_cfg c0 = {HAL_EDGES_RPM0, ppr0, 0, 0};
    rpm_cfg c1 = {HAL_EDGES_RPM1, ppr1, 0, 0};
    rpm_init(&g_r[0], &c0, 0);
    rpm_init(&g_r[1], &c1, 0);
    g_t = 0;
    g_next[0] = g_next[1] = 0;
}

/* Runs `ms` milliseconds of a rotor at `rpm`, polling every 10 ms. */
static void spin(int ch, double rpm, uint8_t ppr, int ms)
{
    double period = 60e6 / (rpm * ppr);
    double *next = g_next;
    if (next[ch] < g_t) {
        next[ch] = g_t;
    }
    for (int k = 0; k < ms / 10; k++) {
        uint32_t end = g_t + 10000;
        while (next[ch] < end) {
            hp_edge_push(ch ? HAL_EDGES_RPM1 : HAL_EDGES_RPM0, (uint32_t)next[ch], true);
            hp_edge_push(ch ? HAL_EDGES_RPM1 : HAL_EDGES_RPM0, (uint32_t)next[ch] + 20, false);
            next[ch] += period;
        }
        g_t = end;
        hp_time_set(g_t);
        rpm_poll(&g_r[ch], g_t);
    }
}

static void test_speeds(void)
{
    setup(1, 2);
    CHECK(g_r[0].sample.stale);
    spin(0, 3000.0, 1, 200);
    CHECK_NEAR(g_r[0].sample.rpm, 3000.0, 3000.0 * 0.002);
    CHECK(!g_r[0].sample.stale);
    CHECK_EQ(g_r[0].health, DRV_HEALTH_OK);
    spin(1, 12000.0, 2, 200);
    CHECK_NEAR(g_r[1].sample.rpm, 12000.0, 12000.0 * 0.002);
    spin(0, 1500.0, 1, 300);
    CHECK_NEAR(g_r[0].sample.rpm, 1500.0, 1500.0 * 0.002);
    /* reconfigure pulses per revolution: the same pulse train reads half */
    CHECK_EQ(rpm_set_ppr(&g_r[0], 0), HAL_ERR_ARG);
    CHECK_EQ(rpm_set_ppr(&g_r[0], 2), HAL_OK);
    spin(0, 750.0, 2, 300); /* 1500 pulses/min with 2 per rev */
    CHECK_NEAR(g_r[0].sample.rpm, 750.0, 750.0 * 0.002);
}

static void test_glitch(void)
{
    setup(1, 1);
    spin(0, 6000.0, 1, 100);
    /* a spike 10 us after the last real pulse (period 10 ms) */
    hp_edge_push(HAL_EDGES_RPM0, (uint32_t)(g_next[0] - 10000.0 + 10.0), true);
    spin(0, 6000.0, 1, 100);
    CHECK_EQ(g_r[0].cnt.glitches, 1);
    CHECK_NEAR(g_r[0].sample.rpm, 6000.0, 6000.0 * 0.003);
}

static void test_stop_goes_stale(void)
{
    setup(1, 1);
    spin(0, 2400.0, 1, 100);
    CHECK(!g_r[0].sample.stale);
    uint32_t last = g_r[0].sample.t_us;
    for (int i = 0; i < 45; i++) {
        g_t += 10000;
        rpm_poll(&g_r[0], g_t);
    }
    CHECK(!g_r[0].sample.stale); /* 450 ms: not yet */
    for (int i = 0; i < 10; i++) {
        g_t += 10000;
        rpm_poll(&g_r[0], g_t);
    }
    CHECK(g_r[0].sample.stale);
    CHECK_EQ(g_r[0].sample.rpm, 0.0);
    CHECK_EQ(g_r[0].cnt.stale, 1);
    CHECK_EQ(g_r[0].health, DRV_HEALTH_STALE);
    CHECK(g_t - last > 500000);
    /* restarting: the first pulse after the stop gives no figure, the next do */
    spin(0, 2400.0, 1, 100);
    CHECK(!g_r[0].sample.stale);
    CHECK_NEAR(g_r[0].sample.rpm, 2400.0, 2400.0 * 0.003);
}

static void test_overrun_bounded(void)
{
    setup(1, 1);
    for (uint32_t i = 0; i < HP_EDGE_QUEUE + 10; i++) {
        hp_edge_push(HAL_EDGES_RPM0, 1000 + i * 1000, true);
    }
    hp_time_set(200000);
    rpm_poll(&g_r[0], 200000);
    CHECK_EQ(g_r[0].cnt.edge_overruns, 10);
    CHECK_EQ(hp_edges_pending(HAL_EDGES_RPM0), HP_EDGE_QUEUE - CFG_DRV_MAX_EDGES_PER_POLL);
    CHECK_NEAR(g_r[0].sample.rpm, 60000.0, 1.0); /* 1 ms period */
}

int main(void)
{
    RUN(test_speeds);
    RUN(test_glitch);
    RUN(test_stop_goes_stale);
    RUN(test_overrun_bounded);
    return test_summary("test_drv_rpm");
}
