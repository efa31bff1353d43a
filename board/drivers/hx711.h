/*
 * Avia Semiconductor HX711 24-bit load-cell ADC, bit-banged on two GPIOs.
 *
 * Reference: Avia HX711 datasheet ("24-Bit Analog-to-Digital Converter
 * (ADC) for Weigh Scales"): DOUT goes low when a conversion is ready; the
 * host clocks 24 data bits MSB first out on DOUT, sampled after each PD_SCK
 * rising edge (T2 <= 0.1 us), plus 1 extra pulse for channel A gain 128
 * next (25 pulses; 26 = B gain 32, 27 = A gain 64); PD_SCK high time T3
 * 0.2..50 us, low time T4 >= 0.2 us; PD_SCK high for more than 60 us powers
 * the chip down; output data rate 10 Hz or 80 Hz (RATE pin); data are 24-bit
 * two's complement, 0x800000..0x7FFFFF at the input range limits.
 *
 * The driver never waits for ready: each poll reads DOUT once and, only if
 * it is low, clocks the 25 pulses (each high phase inside a critical section
 * of about 1 us, so an interrupt cannot stretch it towards power-down; the
 * whole read takes about 50 us of hal_delay_us). DOUT never low within
 * cfg->ready_timeout_us: ABSENT before the first sample, STALE after; 
 * CFG_HX711_STUCK_SAMPLES identical readings in a row: STUCK; a reading at
 * the range limit is counted as saturated.
 */
#ifndef HX711_H
#define HX711_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#ifndef CFG_HX711_STUCK_SAMPLES
#define CFG_HX711_STUCK_SAMPLES 40u /* 0.5 s at 80 Hz of bit-identical 24-bit readings */
#endif
#define HX711_PULSES_A128 25u
#define HX711_RAW_MAX 0x7FFFFF
#define HX711_RAW_MIN (-0x800000)
#define HX711_TARE_MAX 255u

typedef struct {
    hal_pin sck;
    hal_pin dout;
    float scale;               /* value = (raw - offset) * scale; 0 means 1 */
    uint32_t ready_timeout_us; /* 0 means 500000 (5 conversion periods at 10 Hz) */
} hx711_cfg;

typedef struct {
    uint32_t t_us;  /* poll time the reading was clocked out */
    int32_t raw;    /* sign-extended 24-bit */
    float value;    /* (raw - tare offset) * scale */
    bool tared;
} hx711_sample;

typedef struct {
    uint32_t samples;
    uint32_t saturated;
    uint32_t not_ready_timeouts; /* transitions into ABSENT/STALE */
    uint32_t stuck;              /* transitions into STUCK */
} hx711_counters;

typedef struct {
    hx711_cfg cfg;
    int32_t offset;
    bool tared;
    uint8_t tare_left;  /* samples still to average */
    uint8_t tare_total;
    int64_t tare_sum;
    int32_t last_raw;
    uint16_t same_count;
    bool ever;
    uint32_t t_ready_us; /* last sample (or init) */
    drv_health health;
    hx711_sample sample;
    hx711_counters cnt;
} hx711_dev;

void hx711_init(hx711_dev *d, const hx711_cfg *cfg, uint32_t now_us);
bool hx711_poll(hx711_dev *d, uint32_t now_us);
/* Averages the next n (1..255) readings into the tare offset; 0 is refused. */
int hx711_tare(hx711_dev *d, uint8_t n);
/* true while a tare is being collected. */
bool hx711_taring(const hx711_dev *d);
void hx711_set_scale(hx711_dev *d, float scale);
/* Sign-extends a 24-bit two's complement reading. */
int32_t hx711_sign_extend(uint32_t raw24);
uint32_t hx711_errors(const hx711_dev *d);

#endif /* HX711_H */
