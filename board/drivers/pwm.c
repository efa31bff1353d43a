/*
 * PWM outputs with per-channel limits; see pwm.h.
 */
#include "pwm.h"

#include <string.h>

pwm_cfg pwm_cfg_default(void)
{
    pwm_cfg c;
    memset(&c, 0, sizeof c);
    c.group_kind[0] = PWM_GROUP_SERVO;
    for (unsigned g = 1; g < CFG_PWM_GROUPS; g++) {
        c.group_kind[g] = PWM_GROUP_ESC;
    }
    return c;
}

uint16_t pwm_max_pulse_for_rate(uint16_t rate_hz)
{
    if (rate_hz == 0) {
        return PWM_ABS_MAX_US;
    }
    uint32_t period = 1000000u / rate_hz;
    uint32_t m = period > PWM_PERIOD_MARGIN_US ? period - PWM_PERIOD_MARGIN_US : 0;
    return (uint16_t)(m < PWM_ABS_MAX_US ? m : PWM_ABS_MAX_US);
}

static bool rate_allowed(pwm_group_kind k, uint16_t hz)
{
    if (k == PWM_GROUP_SERVO) {
        return hz >= PWM_SERVO_MIN_HZ && hz <= PWM_SERVO_MAX_HZ;
    }
    return hz >= PWM_ESC_MIN_HZ && hz <= PWM_ESC_MAX_HZ;
}

static uint16_t clamp_u16(uint16_t v, uint16_t lo, uint16_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

int pwm_set_rate(pwm_dev *d, uint8_t group, uint16_t rate_hz)
{
    if (group >= CFG_PWM_GROUPS || !rate_allowed(d->kind[group], rate_hz)) {
        d->cnt.rejected++;
        return HAL_ERR_ARG;
    }
    uint16_t maxp = pwm_max_pulse_for_rate(rate_hz);
    for (unsigned c = group * PWM_CHANNELS_PER_GROUP; c < (group + 1u) * PWM_CHANNELS_PER_GROUP; c++) {
        if (d->max_us[c] > maxp) {
            d->cnt.rejected++;
            return HAL_ERR_ARG;
        }
    }
    int r = hal_pwm_set_rate(group, rate_hz);
    if (r != HAL_OK) {
        d->cnt.hal_errors++;
        return r;
    }
    d->rate_hz[group] = rate_hz;
    return HAL_OK;
}

int pwm_set_limits(pwm_dev *d, uint8_t channel, uint16_t min_us, uint16_t max_us)
{
    if (channel >= CFG_PWM_CHANNELS || min_us < PWM_ABS_MIN_US || max_us > PWM_ABS_MAX_US ||
        min_us > max_us || max_us > pwm_max_pulse_for_rate(d->rate_hz[pwm_group_of(channel)])) {
        d->cnt.rejected++;
        return HAL_ERR_ARG;
    }
    d->min_us[channel] = min_us;
    d->max_us[channel] = max_us;
    return HAL_OK;
}

uint16_t pwm_write(pwm_dev *d, uint8_t channel, uint16_t pulse_us)
{
    if (channel >= CFG_PWM_CHANNELS) {
        d->cnt.rejected++;
        return 0;
    }
    /* The limits were checked when set; clamp to the absolute window again
     * so that even a corrupted limit cannot reach the timer. */
    uint16_t lo = clamp_u16(d->min_us[channel], PWM_ABS_MIN_US, PWM_ABS_MAX_US);
    uint16_t hi = clamp_u16(d->max_us[channel], lo, PWM_ABS_MAX_US);
    uint16_t v = clamp_u16(pulse_us, lo, hi);
    uint8_t bit = (uint8_t)(1u << channel);
    if (v != pulse_us) {
        d->cnt.clamped++;
        d->clamped_mask = (uint8_t)(d->clamped_mask | bit);
    } else {
        d->clamped_mask = (uint8_t)(d->clamped_mask & ~bit);
    }
    d->cmd_us[channel] = v;
    d->cnt.writes++;
    hal_pwm_write(channel, v);
    return v;
}

void pwm_stop(pwm_dev *d, uint8_t channel)
{
    if (channel >= CFG_PWM_CHANNELS) {
        d->cnt.rejected++;
        return;
    }
    d->cmd_us[channel] = 0;
    d->clamped_mask = (uint8_t)(d->clamped_mask & ~(1u << channel));
    hal_pwm_write(channel, 0);
}

uint16_t pwm_read(const pwm_dev *d, uint8_t channel)
{
    (void)d;
    return channel < CFG_PWM_CHANNELS ? hal_pwm_read(channel) : 0;
}

int pwm_init(pwm_dev *d, const pwm_cfg *cfg)
{
    memset(d, 0, sizeof *d);
    int first_err = HAL_OK;
    for (unsigned g = 0; g < CFG_PWM_GROUPS; g++) {
        d->kind[g] = cfg->group_kind[g] == PWM_GROUP_SERVO ? PWM_GROUP_SERVO : PWM_GROUP_ESC;
        d->rate_hz[g] = 50;
    }
    for (unsigned c = 0; c < CFG_PWM_CHANNELS; c++) {
        d->min_us[c] = 1000;
        d->max_us[c] = 2000;
        uint16_t lo = cfg->min_us[c] ? cfg->min_us[c] : 1000u;
        uint16_t hi = cfg->max_us[c] ? cfg->max_us[c] : 2000u;
        int r = pwm_set_limits(d, (uint8_t)c, lo, hi);
        if (r != HAL_OK && first_err == HAL_OK) {
            first_err = r;
        }
    }
    for (unsigned g = 0; g < CFG_PWM_GROUPS; g++) {
        uint16_t hz = cfg->group_rate_hz[g] ? cfg->group_rate_hz[g] : 50u;
        int r = pwm_set_rate(d, (uint8_t)g, hz);
        if (r != HAL_OK) {
            if (first_err == HAL_OK) {
                first_err = r;
            }
            if (pwm_set_rate(d, (uint8_t)g, 50u) != HAL_OK) {
                d->rate_hz[g] = 50u; /* the HAL refused 50 Hz too: counted in hal_errors */
            }
        }
    }
    for (unsigned c = 0; c < CFG_PWM_CHANNELS; c++) {
        uint16_t v = cfg->initial_us[c] ? cfg->initial_us[c] : d->min_us[c];
        (void)pwm_write(d, (uint8_t)c, v);
    }
    d->clamped_mask = 0;
    d->cnt.clamped = 0;
    d->cnt.writes = 0;
    return first_err;
}
