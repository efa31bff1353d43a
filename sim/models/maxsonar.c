#include "maxsonar.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define MAXSONAR_POWER_UP_US 250000u /* datasheet: first reading 250 ms after power-up (calibration) */

void maxsonar_init(maxsonar_model *m, uint64_t seed, double noise_m, bool present)
{
    memset(m, 0, sizeof *m);
    sim_rng_seed(&m->rng, seed, 0x50Au);
    m->noise_m = noise_m;
    m->present = present;
    maxsonar_power_on(m, 0);
}

void maxsonar_power_on(maxsonar_model *m, uint64_t now_us)
{
    uart_wire_init(&m->out, 9600u, 10u);
    m->next_cycle_us = now_us + MAXSONAR_POWER_UP_US;
    m->fall_us = 0;
}

void maxsonar_tick(maxsonar_model *m, uint64_t now_us, double range_m,
                   void (*edge)(void *ctx, uint64_t t_us, bool rising), void *ctx)
{
    if (!m->present) {
        return;
    }
    for (;;) {
        if (m->fall_us && m->fall_us <= now_us) {
            edge(ctx, m->fall_us, false);
            char s[8];
            int n = snprintf(s, sizeof s, "R%03u\r", (unsigned)m->pending_cm);
            uart_wire_send(&m->out, m->fall_us, (const uint8_t *)s, (size_t)n);
            m->readings++;
            m->fall_us = 0;
            continue;
        }
        if (m->fall_us == 0 && m->next_cycle_us <= now_us) {
            uint64_t t0 = m->next_cycle_us;
            m->next_cycle_us += MAXSONAR_PERIOD_US;
            double cm = range_m * 100.0 + m->noise_m * 100.0 * sim_rng_normal(&m->rng);
            unsigned v;
            if (m->no_echo || range_m < 0 || cm >= (double)MAXSONAR_NO_TARGET_CM) {
                v = MAXSONAR_NO_TARGET_CM;
            } else if (cm <= (double)MAXSONAR_MIN_CM) {
                v = MAXSONAR_MIN_CM;
            } else {
                v = (unsigned)lrint(cm);
            }
            m->pending_cm = (uint16_t)v;
            edge(ctx, t0, true);
            m->fall_us = t0 + (uint64_t)v * MAXSONAR_US_PER_CM;
            continue;
        }
        break;
    }
}
