/*
 * HX711 load-cell ADC, bit-banged; see hx711.h for the timing it keeps.
 */
#include "hx711.h"

#include <string.h>

/* PD_SCK high and low phases: datasheet T3 (high, 0.2..50 us) and T4
 * (low, >= 0.2 us); 1 us each leaves margin for slow GPIO edges. */
#define HX711_T_HIGH_US 1u
#define HX711_T_LOW_US 1u

int32_t hx711_sign_extend(uint32_t raw24)
{
    raw24 &= 0xFFFFFFu;
    if (raw24 & 0x800000u) {
        return (int32_t)raw24 - 0x1000000;
    }
    return (int32_t)raw24;
}

void hx711_init(hx711_dev *d, const hx711_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.scale == 0.0f) {
        d->cfg.scale = 1.0f;
    }
    if (d->cfg.ready_timeout_us == 0) {
        d->cfg.ready_timeout_us = 500000;
    }
    /* PD_SCK low: wakes the chip from power-down (datasheet: power-down
     * control; it resets and restarts conversions on the way out). */
    hal_gpio_write(d->cfg.sck, false);
    d->t_ready_us = now_us;
    d->health = DRV_HEALTH_INIT;
}

int hx711_tare(hx711_dev *d, uint8_t n)
{
    if (n == 0) {
        return HAL_ERR_ARG;
    }
    d->tare_left = n;
    d->tare_total = n;
    d->tare_sum = 0;
    return HAL_OK;
}

bool hx711_taring(const hx711_dev *d) { return d->tare_left > 0; }

void hx711_set_scale(hx711_dev *d, float scale) { d->cfg.scale = scale; }

static uint32_t clock_out(const hx711_dev *d)
{
    uint32_t v = 0;
    for (unsigned i = 0; i < HX711_PULSES_A128; i++) {
        /* The high phase must not be stretched past 60 us by an interrupt,
         * or the chip powers down mid-read: keep it inside a critical section. */
        uint32_t irq = hal_irq_save();
        hal_gpio_write(d->cfg.sck, true);
        hal_delay_us(HX711_T_HIGH_US);
        bool bit = hal_gpio_read(d->cfg.dout);
        hal_gpio_write(d->cfg.sck, false);
        hal_irq_restore(irq);
        if (i < 24u) {
            v = (v << 1) | (bit ? 1u : 0u);
        }
        hal_delay_us(HX711_T_LOW_US);
    }
    return v;
}

bool hx711_poll(hx711_dev *d, uint32_t now_us)
{
    if (hal_gpio_read(d->cfg.dout)) {
        /* Not ready; check how long it has been. */
        if (drv_elapsed_us(now_us, d->t_ready_us) > d->cfg.ready_timeout_us) {
            drv_health h = d->ever ? DRV_HEALTH_STALE : DRV_HEALTH_ABSENT;
            if (d->health != h) {
                d->health = h;
                d->cnt.not_ready_timeouts++;
            }
        }
        return false;
    }
    int32_t raw = hx711_sign_extend(clock_out(d));
    d->ever = true;
    d->t_ready_us = now_us;
    d->cnt.samples++;
    if (raw == HX711_RAW_MAX || raw == HX711_RAW_MIN) {
        d->cnt.saturated++;
    }
    if (d->cnt.samples > 1 && raw == d->last_raw) {
        if (d->same_count < 0xFFFFu) {
            d->same_count++;
        }
    } else {
        d->same_count = 0;
    }
    d->last_raw = raw;
    if (d->same_count + 1u >= CFG_HX711_STUCK_SAMPLES) {
        if (d->health != DRV_HEALTH_STUCK) {
            d->cnt.stuck++;
        }
        d->health = DRV_HEALTH_STUCK;
    } else {
        d->health = DRV_HEALTH_OK;
    }
    if (d->tare_left > 0) {
        d->tare_sum += raw;
        d->tare_left--;
        if (d->tare_left == 0) {
            int64_t t = d->tare_sum;
            int64_t n = d->tare_total;
            /* Round to nearest, symmetric about zero. */
            d->offset = (int32_t)((t >= 0 ? t + n / 2 : t - n / 2) / n);
            d->tared = true;
        }
    }
    d->sample.t_us = now_us;
    d->sample.raw = raw;
    d->sample.value = (float)(raw - d->offset) * d->cfg.scale;
    d->sample.tared = d->tared;
    return true;
}

uint32_t hx711_errors(const hx711_dev *d)
{
    return d->cnt.saturated + d->cnt.not_ready_timeouts + d->cnt.stuck;
}
