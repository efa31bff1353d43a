/*
 * Rotor speed from capture edges; see rpm.h.
 */
#include "rpm.h"

#include <string.h>

void rpm_init(rpm_dev *d, const rpm_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.pulses_per_rev == 0) {
        d->cfg.pulses_per_rev = 1;
    }
    if (d->cfg.timeout_us == 0) {
        d->cfg.timeout_us = 500000;
    }
    if (d->cfg.min_period_us == 0) {
        d->cfg.min_period_us = 50;
    }
    d->t_poll_us = now_us;
    d->sample.stale = true;
    d->sample.t_us = now_us;
    d->health = DRV_HEALTH_INIT;
}

int rpm_set_ppr(rpm_dev *d, uint8_t ppr)
{
    if (ppr == 0) {
        return HAL_ERR_ARG;
    }
    d->cfg.pulses_per_rev = ppr;
    d->span_pulses = 0;
    d->t_span0_us = d->t_ref_us;
    return HAL_OK;
}

bool rpm_poll(rpm_dev *d, uint32_t now_us)
{
    hal_edge e[CFG_DRV_MAX_EDGES_PER_POLL];
    size_t n = hal_edges_read(d->cfg.edges, e, CFG_DRV_MAX_EDGES_PER_POLL);
    d->cnt.edge_overruns = hal_edges_overruns(d->cfg.edges);
    d->t_poll_us = now_us;
    bool changed = false;
    for (size_t i = 0; i < n; i++) {
        if (!e[i].rising) {
            continue;
        }
        uint32_t t = e[i].t_us;
        if (!d->have_ref) {
            d->have_ref = true;
            d->t_ref_us = t;
            d->t_span0_us = t;
            d->span_pulses = 0;
            d->cnt.pulses++;
            continue;
        }
        uint32_t p = drv_elapsed_us(t, d->t_ref_us);
        if (p < d->cfg.min_period_us) {
            d->cnt.glitches++;
            continue;
        }
        d->cnt.pulses++;
        if (p > d->cfg.timeout_us) {
            /* The rotor was stopped: this pulse starts a new span. */
            d->t_ref_us = t;
            d->t_span0_us = t;
            d->span_pulses = 0;
            continue;
        }
        d->t_ref_us = t;
        d->span_pulses++;
    }
    if (d->span_pulses > 0) {
        uint32_t span = drv_elapsed_us(d->t_ref_us, d->t_span0_us);
        d->sample.rpm = 60.0e6f * (float)d->span_pulses /
                        ((float)d->cfg.pulses_per_rev * (float)span);
        d->sample.t_us = d->t_ref_us;
        d->sample.stale = false;
        d->health = DRV_HEALTH_OK;
        d->t_span0_us = d->t_ref_us;
        d->span_pulses = 0;
        changed = true;
    }
    uint32_t since = d->have_ref ? drv_elapsed_us(now_us, d->t_ref_us) : 0;
    bool timed_out = d->have_ref && since > d->cfg.timeout_us;
    if (timed_out && !d->sample.stale) {
        d->sample.stale = true;
        d->sample.rpm = 0.0f;
        d->sample.t_us = now_us;
        d->cnt.stale++;
        d->health = DRV_HEALTH_STALE;
        changed = true;
    }
    return changed;
}
