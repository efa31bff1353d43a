/*
 * S.BUS and PPM receiver input; see rc_input.h.
 */
#include "rc_input.h"

#include <string.h>

uint16_t rc_sbus_to_us(uint16_t count)
{
    /* us = 880 + count * 0.625, rounded */
    return (uint16_t)(880u + ((uint32_t)count * 5u + 4u) / 8u);
}

static bool sbus_end_ok(uint8_t b)
{
    return b == 0x00u || (b & 0x0Fu) == 0x04u; /* S.BUS, or S.BUS2 slot markers */
}

bool rc_sbus_decode(const uint8_t frame[RC_SBUS_FRAME_LEN], uint16_t counts[RC_MAX_CHANNELS],
                    uint8_t *flags)
{
    if (frame[0] != RC_SBUS_HEADER || !sbus_end_ok(frame[24])) {
        return false;
    }
    uint32_t acc = 0;
    unsigned bits = 0;
    unsigned ch = 0;
    for (unsigned i = 1; i <= 22u && ch < RC_MAX_CHANNELS; i++) {
        acc |= (uint32_t)frame[i] << bits;
        bits += 8u;
        while (bits >= 11u && ch < RC_MAX_CHANNELS) {
            counts[ch++] = (uint16_t)(acc & 0x7FFu);
            acc >>= 11;
            bits -= 11u;
        }
    }
    *flags = frame[23];
    return true;
}

void rc_init(rc_dev *d, const rc_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.timeout_us == 0) {
        d->cfg.timeout_us = 100000;
    }
    if (d->cfg.protocol == RC_PROTO_SBUS && d->cfg.uart != NULL) {
        /* S.BUS: 100000 baud, 8 data bits, even parity, 2 stop bits. */
        d->cfg.uart->configure(d->cfg.uart, RC_SBUS_BAUD, HAL_PARITY_EVEN, 2);
    }
    d->t_valid_us = now_us;
    d->t_last_byte_us = now_us;
    d->health = DRV_HEALTH_INIT;
    d->sample.protocol = (uint8_t)d->cfg.protocol;
    d->sample.signal = RC_SIGNAL_NONE;
}

void rc_set_protocol(rc_dev *d, rc_protocol p, uint32_t now_us)
{
    rc_cfg c = d->cfg;
    rc_counters keep = d->cnt;
    c.protocol = p;
    rc_init(d, &c, now_us);
    d->cnt = keep;
}

static void accept_frame(rc_dev *d, const uint16_t *us, uint8_t count, rc_signal sig, uint32_t t_us)
{
    /* FRAME_LOST: the receiver repeats stale values; keep the last good ones
     * (unless there are none yet). */
    if (sig != RC_SIGNAL_FRAME_LOST || d->sample.count == 0) {
        memcpy(d->sample.channels, us, (size_t)count * sizeof us[0]);
        d->sample.count = count;
    }
    d->sample.signal = (uint8_t)sig;
    d->sample.protocol = (uint8_t)d->cfg.protocol;
    d->sample.t_us = t_us;
    d->ever = true;
    d->t_valid_us = t_us;
    d->cnt.frames++;
    d->health = DRV_HEALTH_OK;
}

/* Consumes d->sbus[0..sbus_n) as far as it can. */
static bool sbus_scan(rc_dev *d, uint32_t now_us)
{
    bool fresh = false;
    for (;;) {
        uint8_t skip = 0;
        while (skip < d->sbus_n && d->sbus[skip] != RC_SBUS_HEADER) {
            skip++;
        }
        if (skip > 0) {
            d->cnt.bytes_skipped += skip;
            memmove(d->sbus, d->sbus + skip, (size_t)(d->sbus_n - skip));
            d->sbus_n = (uint8_t)(d->sbus_n - skip);
        }
        if (d->sbus_n < RC_SBUS_FRAME_LEN) {
            return fresh;
        }
        uint16_t counts[RC_MAX_CHANNELS];
        uint8_t flags = 0;
        if (!rc_sbus_decode(d->sbus, counts, &flags)) {
            /* A 0x0F that was not a header (a channel byte): resync after it. */
            d->cnt.bad_frames++;
            memmove(d->sbus, d->sbus + 1, (size_t)(d->sbus_n - 1u));
            d->sbus_n--;
            continue;
        }
        uint16_t us[RC_MAX_CHANNELS];
        for (unsigned i = 0; i < RC_MAX_CHANNELS; i++) {
            us[i] = rc_sbus_to_us(counts[i]);
        }
        rc_signal sig = RC_SIGNAL_OK;
        if (flags & RC_SBUS_FLAG_FAILSAFE) {
            sig = RC_SIGNAL_FAILSAFE;
            d->cnt.failsafe_frames++;
        } else if (flags & RC_SBUS_FLAG_FRAME_LOST) {
            sig = RC_SIGNAL_FRAME_LOST;
            d->cnt.lost_frames++;
        }
        accept_frame(d, us, RC_MAX_CHANNELS, sig, now_us);
        fresh = true;
        memmove(d->sbus, d->sbus + RC_SBUS_FRAME_LEN, (size_t)(d->sbus_n - RC_SBUS_FRAME_LEN));
        d->sbus_n = (uint8_t)(d->sbus_n - RC_SBUS_FRAME_LEN);
    }
}

static bool sbus_poll(rc_dev *d, uint32_t now_us)
{
    if (d->cfg.uart == NULL) {
        return false;
    }
    uint8_t buf[CFG_DRV_MAX_BYTES_PER_POLL];
    size_t n = d->cfg.uart->read(d->cfg.uart, buf, sizeof buf);
    d->cnt.rx_overruns = hal_stream_rx_overruns(d->cfg.uart);
    if (n == 0) {
        if (d->sbus_n > 0 && drv_elapsed_us(now_us, d->t_last_byte_us) > CFG_RC_SBUS_GAP_US) {
            /* The line went idle inside a frame: those bytes were not a whole frame. */
            d->cnt.bad_frames++;
            d->cnt.bytes_skipped += d->sbus_n;
            d->sbus_n = 0;
        }
        return false;
    }
    d->t_last_byte_us = now_us;
    bool fresh = false;
    size_t i = 0;
    while (i < n) {
        size_t room = sizeof d->sbus - d->sbus_n;
        size_t k = n - i < room ? n - i : room;
        memcpy(d->sbus + d->sbus_n, buf + i, k);
        d->sbus_n = (uint8_t)(d->sbus_n + k);
        i += k;
        fresh |= sbus_scan(d, now_us);
    }
    return fresh;
}

static bool ppm_poll(rc_dev *d)
{
    hal_edge e[CFG_DRV_MAX_EDGES_PER_POLL];
    size_t n = hal_edges_read(d->cfg.ppm_edges, e, CFG_DRV_MAX_EDGES_PER_POLL);
    bool fresh = false;
    for (size_t i = 0; i < n; i++) {
        if (!e[i].rising) {
            continue;
        }
        uint32_t t = e[i].t_us;
        if (!d->ppm_have_edge) {
            d->ppm_have_edge = true;
            d->ppm_last_us = t;
            continue;
        }
        uint32_t w = drv_elapsed_us(t, d->ppm_last_us);
        d->ppm_last_us = t;
        if (w > CFG_RC_PPM_SYNC_US) {
            if (d->ppm_synced && !d->ppm_void && d->ppm_n >= RC_PPM_MIN_CHANNELS) {
                accept_frame(d, d->ppm_ch, d->ppm_n, RC_SIGNAL_OK, t);
                fresh = true;
            } else if (d->ppm_synced) {
                d->cnt.bad_frames++;
            }
            d->ppm_synced = true;
            d->ppm_void = false;
            d->ppm_n = 0;
            continue;
        }
        if (!d->ppm_synced || d->ppm_void) {
            continue;
        }
        if (w < CFG_RC_PPM_MIN_US || w > CFG_RC_PPM_MAX_US || d->ppm_n >= RC_MAX_CHANNELS) {
            d->cnt.glitches++;
            d->ppm_void = true;
            continue;
        }
        d->ppm_ch[d->ppm_n++] = (uint16_t)w;
    }
    return fresh;
}

bool rc_poll(rc_dev *d, uint32_t now_us)
{
    bool fresh = false;
    if (d->cfg.protocol == RC_PROTO_SBUS) {
        fresh = sbus_poll(d, now_us);
    } else if (d->cfg.protocol == RC_PROTO_PPM) {
        fresh = ppm_poll(d);
    }
    if (!fresh && d->sample.signal != RC_SIGNAL_NONE &&
        drv_elapsed_us(now_us, d->t_valid_us) > d->cfg.timeout_us) {
        d->sample.signal = RC_SIGNAL_NONE;
        d->sample.t_us = now_us;
        d->cnt.timeouts++;
        d->health = DRV_HEALTH_STALE;
        return true;
    }
    if (!d->ever && d->cfg.protocol != RC_PROTO_NONE &&
        drv_elapsed_us(now_us, d->t_valid_us) > d->cfg.timeout_us) {
        d->health = DRV_HEALTH_ABSENT;
    }
    return fresh;
}

bool rc_takeover_active(const rc_dev *d, uint8_t channel, uint16_t threshold_us)
{
    if (channel == 0xFFu || channel >= d->sample.count) {
        return false;
    }
    if (d->sample.signal != RC_SIGNAL_OK && d->sample.signal != RC_SIGNAL_FRAME_LOST) {
        return false;
    }
    return d->sample.channels[channel] >= threshold_us;
}

uint32_t rc_errors(const rc_dev *d)
{
    return d->cnt.bad_frames + d->cnt.glitches + d->cnt.timeouts;
}
