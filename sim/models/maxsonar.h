/*
 * Model of a MaxBotix XL-MaxSonar-EZ4 (MB1240) ranging continuously (pin 4
 * open): every 99 ms (datasheet: 10 Hz read rate) pin 2 goes high for
 * 58 us per cm of range, then pin 5 sends "R" + three digits in cm + CR at
 * 9600 8N1 (TTL after the board's inverter). Range limits: closer than
 * 20 cm reads 20, no target reads 765.
 */
#ifndef SIM_MAXSONAR_H
#define SIM_MAXSONAR_H

#include <stdbool.h>
#include <stdint.h>

#include "rng.h"
#include "uart_wire.h"

#define MAXSONAR_PERIOD_US 99000u
#define MAXSONAR_US_PER_CM 58u
#define MAXSONAR_MIN_CM 20u
#define MAXSONAR_NO_TARGET_CM 765u

typedef struct {
    uart_wire out;
    sim_rng rng;
    uint64_t next_cycle_us;
    uint64_t fall_us;      /* pending falling edge of the pulse (0 = none) */
    uint16_t pending_cm;   /* reading sent after the pulse */
    double noise_m;
    bool no_echo;          /* fault */
    bool present;
    uint32_t readings;
} maxsonar_model;

void maxsonar_init(maxsonar_model *m, uint64_t seed, double noise_m, bool present);
void maxsonar_power_on(maxsonar_model *m, uint64_t now_us);
/* Advances to now_us given the true range in metres (negative: no target).
 * Calls edge(ctx, t, rising) for the pulse-width pin. */
void maxsonar_tick(maxsonar_model *m, uint64_t now_us, double range_m,
                   void (*edge)(void *ctx, uint64_t t_us, bool rising), void *ctx);

#endif
