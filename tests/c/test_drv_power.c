/* Battery voltage/current sense and charge integration through the host
 * port's 12-bit ADC model. */
#include "host_port.h"
#include "power.h"
#include "test_drv_util.h"

static power_dev g_p;

static void setup(void)
{
    hp_power_on();
    /* 10k over 1k divider; hall sensor 40 mV/A, 0 A at 1650 mV */
    power_cfg c = {HAL_ADC_BATTERY_V, HAL_ADC_BATTERY_I, 11.0f, 0.0f, 1650.0f, 25.0f, 0, 100000};
    power_init(&g_p, &c, 0);
}

static void test_voltage_current(void)
{
    setup();
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1527); /* 16.8 V pack (4S full) */
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1650 + 400); /* 10 A */
    CHECK(power_poll(&g_p, 0));
    CHECK_NEAR(g_p.sample.voltage_mv, 16800, 11 * 1); /* one ADC code is 0.8 mV at the pin */
    CHECK_NEAR(g_p.sample.current_ma, 10000, 25 * 1);
    CHECK_EQ(g_p.health, DRV_HEALTH_OK);
    CHECK(!power_poll(&g_p, 50000)); /* before its period */
}

static void test_consumed(void)
{
    setup();
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1400);
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1650 + 400); /* ~10 A */
    uint32_t t = 0;
    for (int i = 0; i <= 360; i++) { /* 36 s at 10 A = 100 mAh */
        power_poll(&g_p, t);
        t += 100000;
    }
    t -= 100000; /* the time of the last poll */
    double amps = (double)g_p.sample.current_ma / 1000.0;
    CHECK_NEAR(g_p.sample.consumed_mah, amps * 36.0 / 3.6, 0.01);
    CHECK_NEAR(g_p.sample.consumed_mah, 100.0, 0.5);
    /* charging current does not reduce the consumed figure */
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1650 - 400);
    float before = g_p.sample.consumed_mah;
    for (int i = 0; i < 20; i++) {
        t += 100000;
        power_poll(&g_p, t);
    }
    CHECK(g_p.sample.consumed_mah <= before + 0.3f); /* only the trapezoid edge */
    CHECK(g_p.sample.current_ma < 0);
    /* a 5 s stall of the loop integrates only CFG_POWER_MAX_GAP_US */
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1650 + 400);
    t += 100000;
    power_poll(&g_p, t);
    before = g_p.sample.consumed_mah;
    t += 5000000;
    power_poll(&g_p, t);
    CHECK_NEAR(g_p.sample.consumed_mah - before, 10.0 * 0.1 / 3.6, 0.01);
    CHECK_EQ(g_p.cnt.gaps_clamped, 1);
    power_reset_consumed(&g_p);
    CHECK_EQ(g_p.sample.consumed_mah, 0.0f);
}

static void test_absent_battery_and_no_sensor(void)
{
    setup();
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 20); /* floating input: 0.2 V */
    power_poll(&g_p, 0);
    CHECK_EQ(g_p.health, DRV_HEALTH_ABSENT);
    hp_power_on();
    power_cfg c = {HAL_ADC_BATTERY_V, HAL_ADC_COUNT, 0.0f, 0.0f, 0.0f, 0.0f, 0, 0};
    power_init(&g_p, &c, 0);
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1000);
    CHECK(power_poll(&g_p, 0));
    CHECK_NEAR(g_p.sample.voltage_mv, 11000, 11); /* default divider 11 */
    CHECK_EQ(g_p.sample.current_ma, 0);
}

static void test_long_run_exact(void)
{
    /* one hour at a steady current at 100 Hz: integer accumulation keeps
     * every 10 ms step (a float accumulator would lose 4 % by then) */
    setup();
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1400);
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1650 + 400);
    uint32_t t = 0;
    power_poll(&g_p, t);
    double amps = (double)g_p.sample.current_ma / 1000.0;
    for (long i = 0; i < 360000; i++) {
        t += 10000;
        power_poll(&g_p, t);
    }
    CHECK_NEAR(g_p.sample.consumed_mah, amps * 1000.0, amps * 1000.0 * 1e-6);
    CHECK(g_p.sample.consumed_mah > 9900.0f);
}

int main(void)
{
    RUN(test_voltage_current);
    RUN(test_consumed);
    RUN(test_absent_battery_and_no_sensor);
    RUN(test_long_run_exact);
    return test_summary("test_drv_power");
}
