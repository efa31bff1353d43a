/*
 * Model of an Avia HX711 24-bit ADC as its two pins see it (datasheet:
 * "24-Bit ADC for Weigh Scales"): DOUT high while converting, low when a
 * conversion is ready; each PD_SCK rising edge shifts the next data bit
 * (MSB first) onto DOUT; after 24 bits, 1-3 more pulses pick the next
 * conversion's channel and gain (25: A/128, 26: B/32, 27: A/64) and DOUT
 * returns high; PD_SCK held high longer than 60 us powers the chip down,
 * and bringing it low again resets it (first data after the settling time,
 * 4 conversion periods). Output rate 80 Hz (RATE pin high) or 10 Hz.
 */
#ifndef SIM_HX711_H
#define SIM_HX711_H

#include <stdbool.h>
#include <stdint.h>

#include "rng.h"

#define HX711_POWER_DOWN_US 60u
#define HX711_FULL_SCALE 0x7FFFFF

typedef struct {
    bool present;
    bool sck;
    uint64_t sck_rise_us;
    bool powered_down;
    uint32_t period_us;       /* 12500 at 80 Hz */
    uint64_t next_ready_us;   /* next conversion completes */
    bool ready;               /* a conversion waits to be read */
    uint32_t data;            /* 24-bit word being shifted */
    uint8_t pulses;           /* PD_SCK pulses in the current read */
    bool dout;
    uint8_t gain_pulses;      /* 25/26/27: set for the next conversion */
    double counts;            /* analogue input in counts (set by the engine) */
    double noise_counts;
    sim_rng rng;
    /* faults */
    bool stuck_not_ready;
    bool frozen;
    uint32_t frozen_word;
    uint32_t conversions, reads;
} hx711_model;

void hx711m_init(hx711_model *m, uint64_t seed, uint64_t stream, bool present, double noise_counts);
void hx711m_power_on(hx711_model *m, uint64_t now_us);
/* Board drives PD_SCK. */
void hx711m_sck(hx711_model *m, uint64_t now_us, bool high);
/* Board reads DOUT. */
bool hx711m_dout(hx711_model *m, uint64_t now_us);

#endif
