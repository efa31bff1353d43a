/*
 * Rotor speed from tachometer pulses captured by a timer (one instance per
 * rotor: HAL_EDGES_RPM0, HAL_EDGES_RPM1).
 *
 * rpm = 60e6 * pulses / (pulses_per_rev * span_us), over the rising edges
 * that arrived since the previous estimate (at least one period). Periods
 * shorter than cfg->min_period_us are glitches (counted, ignored). No pulse
 * for cfg->timeout_us -> rpm 0 and `stale` set (the catalogue's RPM.stale
 * bit); the next two pulses give a fresh figure.
 */
#ifndef RPM_H
#define RPM_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

typedef struct {
    hal_edges_id edges;
    uint8_t pulses_per_rev; /* 0 means 1 */
    uint32_t timeout_us;    /* 0 means 500000 (below 120 rpm at 1 pulse/rev reads as stopped) */
    uint32_t min_period_us; /* 0 means 50 (1.2 Mrpm / ppr: faster is noise) */
} rpm_cfg;

typedef struct {
    uint32_t t_us;  /* time of the last pulse used */
    float rpm;
    bool stale;
} rpm_sample;

typedef struct {
    uint32_t pulses;
    uint32_t glitches;
    uint32_t stale;         /* transitions into stale */
    uint32_t edge_overruns; /* hal_edges_overruns at the last poll */
} rpm_counters;

typedef struct {
    rpm_cfg cfg;
    bool have_ref;
    uint32_t t_ref_us;   /* last accepted pulse */
    uint32_t t_span0_us; /* start of the span being averaged */
    uint32_t span_pulses;
    uint32_t t_poll_us;
    drv_health health;
    rpm_sample sample;
    rpm_counters cnt;
} rpm_dev;

void rpm_init(rpm_dev *d, const rpm_cfg *cfg, uint32_t now_us);
/* true when the figure changed (new pulses, or went stale). */
bool rpm_poll(rpm_dev *d, uint32_t now_us);
/* Pulses per revolution (CONFIG_RPM); 0 is refused with HAL_ERR_ARG. */
int rpm_set_ppr(rpm_dev *d, uint8_t ppr);

#endif /* RPM_H */
