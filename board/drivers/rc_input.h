/*
 * RC receiver input: Futaba S.BUS on a UART (hal_stream_rc) or PPM from
 * capture edges, channels in microseconds, signal state, and the helper the
 * core uses for the safety pilot's takeover switch.
 *
 * S.BUS (Futaba's serial bus, as documented by receiver makers and by the
 * open implementations in PX4/ArduPilot): 100000 baud, 8E2, inverted on the
 * wire (the board inverts it back); 25-byte frames every 7 or 14 ms:
 * 0x0F header, 22 bytes holding 16 channels of 11 bits LSB first, a flags
 * byte (bit0 ch17, bit1 ch18, bit2 frame lost, bit3 failsafe), and an end
 * byte 0x00 (S.BUS2 receivers end with 0x04, 0x14, 0x24 or 0x34, accepted
 * too). Counts map to microseconds as us = 880 + count * 5 / 8 (172 ->
 * 988 us, 992 -> 1500 us, 1811 -> 2012 us, the FrSky/Futaba convention). A
 * frame with a bad end byte is counted and the parser resynchronises on
 * the next 0x0F; a poll that finds the line idle for more than
 * CFG_RC_SBUS_GAP_US inside a partial frame drops it (a frame's bytes are
 * 120 us apart, frames at least 3 ms).
 *
 * PPM (rising edges; one interval per channel, a sync gap longer than
 * CFG_RC_PPM_SYNC_US ends the frame): intervals outside
 * CFG_RC_PPM_MIN_US..CFG_RC_PPM_MAX_US are glitches that void the frame;
 * a frame needs 4..16 channels.
 *
 * Signal: OK; FRAME_LOST when the receiver flags a lost frame (channels keep
 * their last values); FAILSAFE when the receiver reports failsafe; NONE
 * when no valid frame arrived for cfg->timeout_us.
 */
#ifndef RC_INPUT_H
#define RC_INPUT_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#define RC_MAX_CHANNELS 16u
#define RC_SBUS_FRAME_LEN 25u
#define RC_SBUS_HEADER 0x0Fu
#define RC_SBUS_BAUD 100000u
#define RC_SBUS_FLAG_CH17 0x01u
#define RC_SBUS_FLAG_CH18 0x02u
#define RC_SBUS_FLAG_FRAME_LOST 0x04u
#define RC_SBUS_FLAG_FAILSAFE 0x08u
#ifndef CFG_RC_SBUS_GAP_US
#define CFG_RC_SBUS_GAP_US 1000u /* about 8 byte times at 100000 8E2 */
#endif
#ifndef CFG_RC_PPM_SYNC_US
#define CFG_RC_PPM_SYNC_US 3000u
#endif
#ifndef CFG_RC_PPM_MIN_US
#define CFG_RC_PPM_MIN_US 800u
#endif
#ifndef CFG_RC_PPM_MAX_US
#define CFG_RC_PPM_MAX_US 2200u
#endif
#define RC_PPM_MIN_CHANNELS 4u

typedef enum {
    RC_PROTO_NONE = 0, /* catalogue rc_protocol */
    RC_PROTO_SBUS = 1,
    RC_PROTO_PPM = 2,
} rc_protocol;

typedef enum {
    RC_SIGNAL_NONE = 0, /* catalogue rc_signal */
    RC_SIGNAL_OK = 1,
    RC_SIGNAL_FRAME_LOST = 2,
    RC_SIGNAL_FAILSAFE = 3,
} rc_signal;

typedef struct {
    rc_protocol protocol;
    const hal_stream *uart; /* S.BUS stream (configured 100000 8E2 by init) */
    hal_edges_id ppm_edges; /* PPM rising edges */
    uint32_t timeout_us;    /* no valid frame for this long -> NONE; 0 means 100000 */
} rc_cfg;

typedef struct {
    uint32_t t_us;                      /* poll time of the frame's end / sync edge time */
    uint16_t channels[RC_MAX_CHANNELS]; /* us */
    uint8_t count;
    uint8_t signal;                     /* rc_signal */
    uint8_t protocol;                   /* rc_protocol */
} rc_sample;

typedef struct {
    uint32_t frames;        /* valid frames */
    uint32_t lost_frames;   /* S.BUS frames flagged lost */
    uint32_t failsafe_frames;
    uint32_t bad_frames;    /* S.BUS bad end byte, PPM voided frames */
    uint32_t bytes_skipped; /* S.BUS bytes outside any frame */
    uint32_t glitches;      /* PPM intervals out of range */
    uint32_t timeouts;      /* transitions into NONE after a signal */
    uint32_t rx_overruns;
} rc_counters;

typedef struct {
    rc_cfg cfg;
    uint8_t sbus[RC_SBUS_FRAME_LEN];
    uint8_t sbus_n;
    uint32_t t_last_byte_us;
    bool ppm_have_edge;
    bool ppm_synced;
    bool ppm_void;
    uint32_t ppm_last_us;
    uint16_t ppm_ch[RC_MAX_CHANNELS];
    uint8_t ppm_n;
    bool ever;
    uint32_t t_valid_us;
    drv_health health;
    rc_sample sample;
    rc_counters cnt;
} rc_dev;

void rc_init(rc_dev *d, const rc_cfg *cfg, uint32_t now_us);
bool rc_poll(rc_dev *d, uint32_t now_us);
/* Switches protocol (CONFIG_RC); re-initialises the input. */
void rc_set_protocol(rc_dev *d, rc_protocol p, uint32_t now_us);
/* Decodes one 25-byte S.BUS frame into 16 channel counts and the flags
 * byte; false if the header or end byte is wrong. */
bool rc_sbus_decode(const uint8_t frame[RC_SBUS_FRAME_LEN], uint16_t counts[RC_MAX_CHANNELS],
                    uint8_t *flags);
/* S.BUS count to microseconds. */
uint16_t rc_sbus_to_us(uint16_t count);
/* The safety-pilot switch: true only while the signal is OK or FRAME_LOST
 * (the receiver is still in contact), `channel` exists and reads at or above
 * threshold_us. Channel 0xFF (no switch) is never active. */
bool rc_takeover_active(const rc_dev *d, uint8_t channel, uint16_t threshold_us);
uint32_t rc_errors(const rc_dev *d);

#endif /* RC_INPUT_H */
