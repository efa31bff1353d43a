/*
 * MaxBotix serial / pulse-width rangefinder; see sonar_maxbotix.h.
 */
#include "sonar_maxbotix.h"

#include <string.h>

sonar_cfg sonar_cfg_mb1240(const hal_stream *uart, hal_edges_id pw_edges, hal_pin trig)
{
    sonar_cfg c;
    memset(&c, 0, sizeof c);
    c.uart = uart;
    c.pw_edges = pw_edges;
    c.mode = SONAR_MODE_SERIAL;
    c.trig = trig;
    c.mm_per_unit_x10 = 100;  /* XL-MaxSonar serial output is in cm */
    c.pw_us_per_unit = 58;    /* XL-MaxSonar pulse width: 58 us per cm */
    c.min_mm = 200;           /* XL-MaxSonar minimum reported range 20 cm */
    c.no_echo_mm = 7650;      /* MB1240 reports 765 cm when it sees no target */
    c.timeout_us = 500000;    /* 5 readings at the ~10 Hz free-running rate */
    return c;
}

void sonar_init(sonar_dev *d, const sonar_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.mm_per_unit_x10 == 0) {
        d->cfg.mm_per_unit_x10 = 100;
    }
    if (d->cfg.pw_us_per_unit == 0) {
        d->cfg.pw_us_per_unit = 58;
    }
    if (d->cfg.timeout_us == 0) {
        d->cfg.timeout_us = 500000;
    }
    if (d->cfg.no_echo_mm == 0) {
        d->cfg.no_echo_mm = 0xFFFF;
    }
    if (d->cfg.uart != NULL && (d->cfg.mode & SONAR_MODE_SERIAL)) {
        d->cfg.uart->configure(d->cfg.uart, 9600, HAL_PARITY_NONE, 1);
    }
    if ((unsigned)d->cfg.trig < (unsigned)HAL_PIN_COUNT) {
        hal_gpio_write(d->cfg.trig, true);
    }
    d->t_init_us = now_us;
    d->health = DRV_HEALTH_INIT;
    d->sample.status = SONAR_ABSENT;
}

static void reading(sonar_dev *d, uint32_t mm, uint32_t t_us)
{
    if (mm > 0xFFFFu) {
        mm = 0xFFFFu;
    }
    d->sample.t_us = t_us;
    d->sample.distance_mm = (uint16_t)mm;
    if (mm >= d->cfg.no_echo_mm) {
        d->sample.status = SONAR_NO_ECHO;
        d->cnt.no_echo++;
    } else if (mm <= d->cfg.min_mm) {
        d->sample.status = SONAR_OUT_OF_RANGE;
        d->cnt.out_of_range++;
    } else {
        d->sample.status = SONAR_OK;
    }
    d->sample.quality = d->sample.status == SONAR_OK ? 100u : 0u;
    d->cnt.readings++;
    d->ever = true;
    d->t_last_us = t_us;
    d->health = DRV_HEALTH_OK;
}

/* One serial byte; true if a reading completed. */
static bool serial_byte(sonar_dev *d, uint8_t b, uint32_t now_us)
{
    if (b == 'R') {
        if (d->in_frame) {
            d->cnt.malformed++; /* previous frame never ended */
        }
        d->in_frame = true;
        d->line_n = 0;
        return false;
    }
    if (!d->in_frame) {
        return false; /* between frames (or after a bad one): wait for 'R' */
    }
    if (b == '\r') {
        d->in_frame = false;
        if (d->line_n != 3) {
            d->cnt.malformed++;
            return false;
        }
        uint32_t v = 0;
        for (unsigned i = 0; i < 3; i++) {
            v = v * 10u + (uint32_t)(d->line[i] - '0');
        }
        reading(d, (v * d->cfg.mm_per_unit_x10 + 5u) / 10u, now_us);
        return true;
    }
    if (b < '0' || b > '9' || d->line_n >= 3) {
        d->in_frame = false;
        d->cnt.malformed++;
        return false;
    }
    d->line[d->line_n++] = (char)b;
    return false;
}

bool sonar_poll(sonar_dev *d, uint32_t now_us)
{
    bool fresh = false;
    if (d->cfg.uart != NULL && (d->cfg.mode & SONAR_MODE_SERIAL)) {
        uint8_t buf[CFG_DRV_MAX_BYTES_PER_POLL];
        size_t n = d->cfg.uart->read(d->cfg.uart, buf, sizeof buf);
        for (size_t i = 0; i < n; i++) {
            fresh |= serial_byte(d, buf[i], now_us);
        }
        d->cnt.rx_overruns = hal_stream_rx_overruns(d->cfg.uart);
    }
    if (d->cfg.mode & SONAR_MODE_PW) {
        hal_edge e[CFG_DRV_MAX_EDGES_PER_POLL];
        size_t n = hal_edges_read(d->cfg.pw_edges, e, CFG_DRV_MAX_EDGES_PER_POLL);
        uint32_t max_pw = ((uint32_t)d->cfg.no_echo_mm * 10u / d->cfg.mm_per_unit_x10 + 1u) *
                          d->cfg.pw_us_per_unit;
        for (size_t i = 0; i < n; i++) {
            if (e[i].rising) {
                d->pw_high = true;
                d->pw_rise_us = e[i].t_us;
                continue;
            }
            if (!d->pw_high) {
                d->cnt.pw_glitches++;
                continue;
            }
            d->pw_high = false;
            uint32_t w = drv_elapsed_us(e[i].t_us, d->pw_rise_us);
            if (w > max_pw) {
                d->cnt.pw_glitches++;
                continue;
            }
            /* units = w / us_per_unit, rounded; mm = units * mm_per_unit */
            uint32_t mm = (uint32_t)(((uint64_t)w * d->cfg.mm_per_unit_x10 +
                                      (uint64_t)d->cfg.pw_us_per_unit * 5u) /
                                     ((uint64_t)d->cfg.pw_us_per_unit * 10u));
            reading(d, mm, e[i].t_us);
            fresh = true;
        }
    }
    uint32_t ref = d->ever ? d->t_last_us : d->t_init_us;
    if (!fresh && drv_elapsed_us(now_us, ref) > d->cfg.timeout_us) {
        if (!d->ever) {
            if (d->health != DRV_HEALTH_ABSENT) {
                d->health = DRV_HEALTH_ABSENT;
                d->sample.status = SONAR_ABSENT;
                d->sample.quality = 0;
                d->sample.t_us = now_us;
                return true;
            }
        } else if (d->health != DRV_HEALTH_STALE) {
            d->health = DRV_HEALTH_STALE;
            d->sample.status = SONAR_TIMEOUT;
            d->sample.quality = 0;
            d->sample.t_us = now_us;
            d->cnt.timeouts++;
            return true;
        }
    }
    return fresh;
}

uint32_t sonar_errors(const sonar_dev *d)
{
    return d->cnt.malformed + d->cnt.pw_glitches + d->cnt.timeouts;
}
