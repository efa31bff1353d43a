#include "hx711_chip.h"

#include <math.h>
#include <string.h>

#define HX711_SETTLE_PERIODS 4u /* datasheet: settling time 50 ms at 80 Hz = 4 output periods */

void hx711m_init(hx711_model *m, uint64_t seed, uint64_t stream, bool present, double noise_counts)
{
    memset(m, 0, sizeof *m);
    sim_rng_seed(&m->rng, seed, 0x711u + stream);
    m->present = present;
    m->noise_counts = noise_counts;
    m->period_us = 12500u;
    hx711m_power_on(m, 0);
}

void hx711m_power_on(hx711_model *m, uint64_t now_us)
{
    m->powered_down = false;
    m->ready = false;
    m->pulses = 0;
    m->dout = true;
    m->gain_pulses = 25;
    m->next_ready_us = now_us + (uint64_t)HX711_SETTLE_PERIODS * m->period_us;
}

static void update(hx711_model *m, uint64_t now_us)
{
    if (!m->present || m->powered_down) {
        return;
    }
    if (m->sck && now_us - m->sck_rise_us > HX711_POWER_DOWN_US) {
        m->powered_down = true;
        m->ready = false;
        m->dout = true;
        return;
    }
    while (m->next_ready_us <= now_us) {
        m->next_ready_us += m->period_us;
        if (m->pulses > 0 && m->pulses < 24) {
            continue; /* a read is in progress: the register is not overwritten mid-shift */
        }
        if (m->pulses >= 25) {
            m->gain_pulses = m->pulses > 27 ? 27 : m->pulses; /* the extra pulses chose this conversion */
            m->reads++;
        }
        m->pulses = 0;
        m->conversions++;
        if (m->stuck_not_ready) {
            m->ready = false;
            m->dout = true;
            continue;
        }
        double c = m->counts + m->noise_counts * sim_rng_normal(&m->rng);
        if (m->gain_pulses == 26) {
            c *= 32.0 / 128.0; /* channel B at gain 32 (same bridge here) */
        } else if (m->gain_pulses == 27) {
            c *= 64.0 / 128.0;
        }
        long v = lrint(c);
        if (v > HX711_FULL_SCALE) {
            v = HX711_FULL_SCALE;
        } else if (v < -HX711_FULL_SCALE - 1) {
            v = -HX711_FULL_SCALE - 1;
        }
        uint32_t w = (uint32_t)v & 0xFFFFFFu;
        if (m->frozen) {
            w = m->frozen_word;
        } else {
            m->frozen_word = w;
        }
        m->data = w;
        m->ready = true;
        m->dout = false;
    }
}

void hx711m_sck(hx711_model *m, uint64_t now_us, bool high)
{
    if (!m->present) {
        return;
    }
    update(m, now_us);
    if (high == m->sck) {
        return;
    }
    m->sck = high;
    if (high) {
        m->sck_rise_us = now_us;
        if (m->powered_down) {
            return;
        }
        if (m->ready || m->pulses > 0) {
            m->pulses++;
            if (m->pulses <= 24) {
                m->dout = ((m->data >> (24 - m->pulses)) & 1u) != 0;
            } else {
                m->dout = true;
                m->ready = false;
            }
        }
    } else {
        if (m->powered_down) {
            /* PD_SCK low again: reset and restart at channel A, gain 128 */
            hx711m_power_on(m, now_us);
            return;
        }
    }
}

bool hx711m_dout(hx711_model *m, uint64_t now_us)
{
    if (!m->present) {
        return true; /* the board's pull-up: a missing chip never reads ready */
    }
    update(m, now_us);
    return m->dout;
}
