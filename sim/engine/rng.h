/*
 * Deterministic noise for the emulator: xoshiro256** (Blackman and Vigna,
 * 2018) seeded by splitmix64, one independent stream per noise source so
 * adding a source never shifts another source's sequence.
 */
#ifndef SIM_RNG_H
#define SIM_RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];
    double spare;   /* second Box-Muller deviate */
    int has_spare;
} sim_rng;

/* Seeds stream `stream` of the run seeded with `seed`. */
void sim_rng_seed(sim_rng *r, uint64_t seed, uint64_t stream);
uint64_t sim_rng_u64(sim_rng *r);
/* Uniform in [0, 1). */
double sim_rng_uniform(sim_rng *r);
/* Standard normal deviate (Marsaglia polar method). */
double sim_rng_normal(sim_rng *r);

#endif
