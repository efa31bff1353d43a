/*
 * What every driver in board/drivers shares: the health verdict, wrap-safe
 * time arithmetic, and the per-poll work bounds.
 *
 * Driver conventions (see README.md in this directory):
 *  - a driver instance is a caller-owned struct `x_dev` plus a const
 *    `x_cfg` that names its bus (a hal_stream, a hal_spi_dev, an edges id,
 *    pins, ADC channels); no driver touches a peripheral it was not given;
 *  - `x_init(dev, cfg, now_us)` fully (re)initialises the instance and never
 *    waits: multi-step chip set-up runs as a state machine inside x_poll;
 *  - `x_poll(dev, now_us)` does a bounded amount of work (at most the
 *    CFG_DRV_* limits below) and returns true when `dev->sample` holds a new
 *    sample; it never blocks;
 *  - `dev->sample`, `dev->health` and `dev->cnt` are read-only for callers.
 */
#ifndef DRV_COMMON_H
#define DRV_COMMON_H

#include <stdbool.h>
#include <stdint.h>

/* Bytes a stream driver takes from its receive ring per poll. */
#ifndef CFG_DRV_MAX_BYTES_PER_POLL
#define CFG_DRV_MAX_BYTES_PER_POLL 128u
#endif
/* Edges an edge-driven driver takes from its queue per poll. */
#ifndef CFG_DRV_MAX_EDGES_PER_POLL
#define CFG_DRV_MAX_EDGES_PER_POLL 32u
#endif

typedef enum {
    DRV_HEALTH_INIT = 0,      /* probing or configuring: no verdict yet */
    DRV_HEALTH_OK = 1,        /* fresh, valid data */
    DRV_HEALTH_ABSENT = 2,    /* never answered / never produced data */
    DRV_HEALTH_WRONG_ID = 3,  /* answered, but is not the part we drive */
    DRV_HEALTH_STALE = 4,     /* worked, then no fresh data within the timeout */
    DRV_HEALTH_STUCK = 5,     /* data frozen: identical readings too long */
    DRV_HEALTH_BUS_ERROR = 6, /* transfers fail (the HAL returned an error) */
} drv_health;

/* Short name of a health state, for TEXT messages and test output. */
const char *drv_health_name(drv_health h);

/* true for the states in which the data may be used. */
static inline bool drv_health_ok(drv_health h) { return h == DRV_HEALTH_OK; }

/* Microseconds from `then` to `now` on the wrapping u32 board clock. */
static inline uint32_t drv_elapsed_us(uint32_t now, uint32_t then) { return (uint32_t)(now - then); }

/* true if `now` is at or past `deadline` (wrap-safe for spans < 35 min). */
static inline bool drv_time_reached(uint32_t now, uint32_t deadline)
{
    return (int32_t)(now - deadline) >= 0;
}

/* Saturating u16 view of a u32 counter (STATUS carries u16 counters). */
static inline uint16_t drv_sat16(uint32_t v) { return v > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)v; }

#endif /* DRV_COMMON_H */
