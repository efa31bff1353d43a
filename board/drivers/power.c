/*
 * Battery voltage, current and consumed charge; see power.h.
 */
#include "power.h"

#include <string.h>

void power_init(power_dev *d, const power_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.v_gain == 0.0f) {
        d->cfg.v_gain = 11.0f;
    }
    if (d->cfg.present_mv == 0) {
        d->cfg.present_mv = 1000;
    }
    if (d->cfg.period_us == 0) {
        d->cfg.period_us = 10000;
    }
    d->t_last_us = now_us;
    d->health = DRV_HEALTH_INIT;
}

void power_reset_consumed(power_dev *d)
{
    d->consumed_2maus = 0;
    d->sample.consumed_mah = 0.0f;
}

static bool has_current(const power_dev *d)
{
    return d->cfg.i_ch < HAL_ADC_COUNT && d->cfg.i_ma_per_mv != 0.0f;
}

bool power_poll(power_dev *d, uint32_t now_us)
{
    uint32_t dt = drv_elapsed_us(now_us, d->t_last_us);
    if (d->started && dt < d->cfg.period_us) {
        return false;
    }
    float vpin = (float)hal_adc_read_mv(d->cfg.v_ch);
    float vb = vpin * d->cfg.v_gain + d->cfg.v_offset_mv;
    if (vb < 0.0f) {
        vb = 0.0f;
    }
    int32_t ma = 0;
    if (has_current(d)) {
        float ipin = (float)hal_adc_read_mv(d->cfg.i_ch);
        float f = (ipin - d->cfg.i_zero_mv) * d->cfg.i_ma_per_mv;
        if (f > 2.0e9f) {
            f = 2.0e9f;
        } else if (f < -2.0e9f) {
            f = -2.0e9f;
        }
        ma = (int32_t)(f + (f >= 0.0f ? 0.5f : -0.5f));
    }
    if (d->started) {
        if (dt > CFG_POWER_MAX_GAP_US) {
            dt = CFG_POWER_MAX_GAP_US;
            d->cnt.gaps_clamped++;
        }
        /* integer mA*us (2 x the trapezoid), exact over any run time */
        int64_t twice = ((int64_t)d->last_ma + (int64_t)ma) * (int64_t)dt;
        if (twice > 0) {
            d->consumed_2maus += twice;
        }
    }
    d->started = true;
    d->t_last_us = now_us;
    d->last_ma = ma;
    d->sample.t_us = now_us;
    d->sample.voltage_mv = (uint32_t)(vb + 0.5f);
    d->sample.current_ma = ma;
    d->sample.consumed_mah = (float)d->consumed_2maus * (1.0f / 7.2e9f); /* 2 x 3600e6 mA*us per mAh */
    d->health = d->sample.voltage_mv >= d->cfg.present_mv ? DRV_HEALTH_OK : DRV_HEALTH_ABSENT;
    d->cnt.samples++;
    return true;
}
