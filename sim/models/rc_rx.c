#include "rc_rx.h"

#include <string.h>

void rc_rx_init(rc_rx_model *m, rc_rx_protocol p)
{
    memset(m, 0, sizeof *m);
    m->protocol = p;
    for (unsigned i = 0; i < RC_RX_CHANNELS; i++) {
        m->channels_us[i] = 1500;
    }
    m->channels_us[2] = 1000; /* throttle stick low (mode 2, channel 3) */
    m->channels_us[4] = 1000; /* takeover switch off */
    rc_rx_power_on(m, 0);
}

void rc_rx_power_on(rc_rx_model *m, uint64_t now_us)
{
    uart_wire_init(&m->out, 100000u, 12u); /* 8E2: start + 8 + parity + 2 stop */
    m->next_frame_us = now_us + 20000u;    /* receiver bound and sending 20 ms after power-up */
}

static uint16_t us_to_count(uint16_t us)
{
    int c = ((int)us - 880) * 8 / 5;
    if (c < 0) {
        c = 0;
    }
    if (c > 2047) {
        c = 2047;
    }
    return (uint16_t)c;
}

void rc_rx_sbus_encode(const uint16_t us[RC_RX_CHANNELS], uint8_t flags, uint8_t out[25])
{
    memset(out, 0, 25);
    out[0] = 0x0F;
    uint32_t acc = 0;
    unsigned bits = 0, k = 1;
    for (unsigned i = 0; i < RC_RX_CHANNELS; i++) {
        acc |= (uint32_t)us_to_count(us[i]) << bits;
        bits += 11;
        while (bits >= 8) {
            out[k++] = (uint8_t)(acc & 0xFFu);
            acc >>= 8;
            bits -= 8;
        }
    }
    out[23] = flags;
    out[24] = 0x00;
}

void rc_rx_tick(rc_rx_model *m, uint64_t now_us, void (*edge)(void *ctx, uint64_t t_us, bool rising),
                void *ctx)
{
    while (m->protocol != RC_RX_NONE && m->next_frame_us <= now_us) {
        uint64_t t0 = m->next_frame_us;
        if (m->protocol == RC_RX_SBUS) {
            uint8_t f[25];
            uint8_t flags = (uint8_t)((m->frame_lost ? 0x04u : 0u) | (m->failsafe ? 0x08u : 0u));
            rc_rx_sbus_encode(m->channels_us, flags, f);
            uart_wire_send(&m->out, t0, f, sizeof f);
            m->next_frame_us += RC_RX_SBUS_PERIOD_US;
        } else {
            uint64_t t = t0;
            if (!m->failsafe) { /* a PPM receiver in failsafe stops its pulses */
                for (unsigned i = 0; i < RC_RX_PPM_CHANNELS; i++) {
                    edge(ctx, t, true);
                    t += m->channels_us[i];
                }
                edge(ctx, t, true); /* end of the last channel */
            }
            m->next_frame_us += RC_RX_PPM_FRAME_US;
        }
        m->frames++;
    }
}
