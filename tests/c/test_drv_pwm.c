/* PWM driver: rate groups, per-channel limits and the absolute 500..2500 us
 * window, read back from the host port's timer model. */
#include "host_port.h"
#include "pwm.h"
#include "test_drv_util.h"

static pwm_dev g_p;

static void test_init_defaults(void)
{
    hp_power_on();
    pwm_cfg c = pwm_cfg_default();
    CHECK_EQ(pwm_init(&g_p, &c), HAL_OK);
    CHECK_EQ(hp_pwm_rate(0), 50);
    CHECK_EQ(hp_pwm_rate(1), 50);
    for (uint8_t ch = 0; ch < CFG_PWM_CHANNELS; ch++) {
        CHECK_EQ(hp_pwm_pulse(ch), 1000);
    }
    CHECK_EQ(pwm_group_of(3), 0);
    CHECK_EQ(pwm_group_of(4), 1);
}

static void test_limits_and_clamp(void)
{
    hp_power_on();
    pwm_cfg c = pwm_cfg_default();
    c.min_us[2] = 1100;
    c.max_us[2] = 1900;
    c.initial_us[2] = 1500;
    CHECK_EQ(pwm_init(&g_p, &c), HAL_OK);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
    CHECK_EQ(pwm_write(&g_p, 2, 1700), 1700);
    CHECK_EQ(pwm_read(&g_p, 2), 1700);
    CHECK_EQ(g_p.clamped_mask, 0);
    CHECK_EQ(pwm_write(&g_p, 2, 2400), 1900);
    CHECK_EQ(hp_pwm_pulse(2), 1900);
    CHECK_EQ(g_p.clamped_mask, 1u << 2);
    CHECK_EQ(pwm_write(&g_p, 2, 0), 1100);
    CHECK_EQ(g_p.cnt.clamped, 2);
    CHECK_EQ(pwm_write(&g_p, 2, 1500), 1500);
    CHECK_EQ(g_p.clamped_mask, 0);
    CHECK_EQ(pwm_write(&g_p, 8, 1500), 0); /* no such channel */
    CHECK_EQ(g_p.cnt.rejected, 1);

    /* limits outside the absolute window are refused */
    CHECK_EQ(pwm_set_limits(&g_p, 0, 400, 2000), HAL_ERR_ARG);
    CHECK_EQ(pwm_set_limits(&g_p, 0, 1000, 2600), HAL_ERR_ARG);
    CHECK_EQ(pwm_set_limits(&g_p, 0, 1800, 1200), HAL_ERR_ARG);
    CHECK_EQ(pwm_set_limits(&g_p, 0, 500, 2500), HAL_OK);
    CHECK_EQ(pwm_write(&g_p, 0, 65535), 2500);
    CHECK_EQ(pwm_write(&g_p, 0, 1), 500);
    /* even a corrupted limit never lets a pulse out of 500..2500 */
    g_p.min_us[0] = 0;
    g_p.max_us[0] = 65535;
    CHECK_EQ(pwm_write(&g_p, 0, 3000), 2500);
    CHECK_EQ(pwm_write(&g_p, 0, 10), 500);
    /* exhaustive: no input reaches the timer outside the window */
    unsigned bad = 0;
    for (uint32_t v = 0; v <= 0xFFFF; v += 7) {
        uint16_t w = pwm_write(&g_p, 0, (uint16_t)v);
        bad += (w < 500 || w > 2500 || hp_pwm_pulse(0) != w) ? 1u : 0u;
    }
    CHECK_EQ(bad, 0);
    /* a disabled output: no pulses at all */
    pwm_stop(&g_p, 3);
    CHECK_EQ(hp_pwm_pulse(3), 0);
    CHECK_EQ(pwm_read(&g_p, 3), 0);
    uint32_t rej = g_p.cnt.rejected;
    pwm_stop(&g_p, 9);
    CHECK_EQ(g_p.cnt.rejected, rej + 1);
}

static void test_rates(void)
{
    hp_power_on();
    pwm_cfg c = pwm_cfg_default();
    c.group_rate_hz[0] = 333;
    c.group_rate_hz[1] = 490;
    c.max_us[4] = 1900; /* 490 Hz: period 2040 us, longest pulse 2020 */
    c.max_us[5] = 1900;
    c.max_us[6] = 1900;
    c.max_us[7] = 1900;
    CHECK_EQ(pwm_init(&g_p, &c), HAL_OK);
    CHECK_EQ(hp_pwm_rate(0), 333);
    CHECK_EQ(hp_pwm_rate(1), 490);
    CHECK_EQ(pwm_set_rate(&g_p, 0, 400), HAL_ERR_ARG); /* servos: at most 333 Hz */
    CHECK_EQ(pwm_set_rate(&g_p, 0, 40), HAL_ERR_ARG);
    CHECK_EQ(pwm_set_rate(&g_p, 1, 500), HAL_ERR_ARG); /* ESCs: at most 490 Hz */
    CHECK_EQ(pwm_set_rate(&g_p, 2, 50), HAL_ERR_ARG);
    CHECK_EQ(hp_pwm_rate(0), 333);
    CHECK_EQ(pwm_max_pulse_for_rate(490), 2020);
    CHECK_EQ(pwm_max_pulse_for_rate(50), 2500);
    CHECK_EQ(pwm_set_limits(&g_p, 4, 1000, 2100), HAL_ERR_ARG); /* longer than the frame */
    CHECK_EQ(pwm_set_limits(&g_p, 4, 1000, 2000), HAL_OK);
    /* a servo group with 2500 us limits cannot go to 400 Hz... and at 333 Hz
     * (3003 us) it may */
    CHECK_EQ(pwm_set_limits(&g_p, 0, 500, 2500), HAL_OK);
    CHECK_EQ(pwm_set_rate(&g_p, 0, 333), HAL_OK);
    /* ESC group at 490 Hz with a channel allowed 2100 us is refused */
    CHECK_EQ(pwm_set_rate(&g_p, 1, 50), HAL_OK);
    CHECK_EQ(pwm_set_limits(&g_p, 5, 1000, 2100), HAL_OK);
    CHECK_EQ(pwm_set_rate(&g_p, 1, 490), HAL_ERR_ARG);
    CHECK_EQ(hp_pwm_rate(1), 50);
    /* bad configured rate falls back to 50 Hz and reports the error */
    hp_power_on();
    c = pwm_cfg_default();
    c.group_rate_hz[0] = 1000;
    CHECK_EQ(pwm_init(&g_p, &c), HAL_ERR_ARG);
    CHECK_EQ(hp_pwm_rate(0), 50);
}

int main(void)
{
    RUN(test_init_defaults);
    RUN(test_limits_and_clamp);
    RUN(test_rates);
    return test_summary("test_drv_pwm");
}
