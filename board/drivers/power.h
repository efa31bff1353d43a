/*
 * Battery voltage and current from the ADC (hal_adc_read_mv), with consumed
 * charge integrated over board time.
 *
 * battery_mv = pin_mv * v_gain + v_offset_mv (a divider of R1 over R2 has
 * v_gain = (R1 + R2) / R2); current_ma = (pin_mv - i_zero_mv) * i_ma_per_mv
 * (a hall sensor with 40 mV/A and 0 A at 1650 mV: i_zero_mv 1650,
 * i_ma_per_mv 25). Consumed mAh integrates current_ma over the time between
 * polls (trapezoid), positive current only counting as discharge; gaps
 * longer than CFG_POWER_MAX_GAP_US are integrated as that gap, so a stalled
 * loop cannot add a burst of fictitious charge.
 */
#ifndef POWER_H
#define POWER_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#ifndef CFG_POWER_MAX_GAP_US
#define CFG_POWER_MAX_GAP_US 100000u
#endif

typedef struct {
    hal_adc_ch v_ch;         /* HAL_ADC_BATTERY_V */
    hal_adc_ch i_ch;         /* HAL_ADC_BATTERY_I; HAL_ADC_COUNT = no current sensor */
    float v_gain;            /* 0 means 11 (10k over 1k divider) */
    float v_offset_mv;
    float i_zero_mv;
    float i_ma_per_mv;       /* 0 means no current sensor */
    uint16_t present_mv;     /* battery_mv below this -> ABSENT; 0 means 1000 */
    uint32_t period_us;      /* sample period (poll returns true once per period); 0 means 10000 */
} power_cfg;

typedef struct {
    uint32_t t_us;
    uint32_t voltage_mv;
    int32_t current_ma;
    float consumed_mah;
} power_sample;

typedef struct {
    uint32_t samples;
    uint32_t gaps_clamped;  /* integration steps shortened to CFG_POWER_MAX_GAP_US */
} power_counters;

typedef struct {
    power_cfg cfg;
    bool started;
    uint32_t t_last_us;
    int32_t last_ma;
    int64_t consumed_2maus; /* twice the discharge, mA*us */
    drv_health health;
    power_sample sample;
    power_counters cnt;
} power_dev;

void power_init(power_dev *d, const power_cfg *cfg, uint32_t now_us);
bool power_poll(power_dev *d, uint32_t now_us);
void power_reset_consumed(power_dev *d);

#endif /* POWER_H */
