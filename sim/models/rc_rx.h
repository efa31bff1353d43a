/*
 * Model of an RC receiver driven by a scripted pilot: Futaba S.BUS frames
 * (25 bytes at 100000 baud 8E2 every 14 ms: 0x0F, 16 channels x 11 bits
 * LSB first, flags, 0x00; counts = (us - 880) * 8 / 5, the Futaba/FrSky
 * convention) or PPM (8 channels, 22.5 ms frame, one rising edge per
 * channel start and one ending the last channel, then the sync gap).
 */
#ifndef SIM_RC_RX_H
#define SIM_RC_RX_H

#include <stdbool.h>
#include <stdint.h>

#include "uart_wire.h"

#define RC_RX_CHANNELS 16u
#define RC_RX_SBUS_PERIOD_US 14000u
#define RC_RX_PPM_FRAME_US 22500u
#define RC_RX_PPM_CHANNELS 8u

typedef enum { RC_RX_NONE = 0, RC_RX_SBUS = 1, RC_RX_PPM = 2 } rc_rx_protocol;

typedef struct {
    rc_rx_protocol protocol;
    uart_wire out;            /* S.BUS bytes */
    uint16_t channels_us[RC_RX_CHANNELS];
    bool failsafe;            /* receiver lost the transmitter: failsafe flag */
    bool frame_lost;
    uint64_t next_frame_us;
    uint32_t frames;
} rc_rx_model;

void rc_rx_init(rc_rx_model *m, rc_rx_protocol p);
void rc_rx_power_on(rc_rx_model *m, uint64_t now_us);
void rc_rx_tick(rc_rx_model *m, uint64_t now_us, void (*edge)(void *ctx, uint64_t t_us, bool rising),
                void *ctx);
/* Encodes one S.BUS frame. */
void rc_rx_sbus_encode(const uint16_t us[RC_RX_CHANNELS], uint8_t flags, uint8_t out[25]);

#endif
