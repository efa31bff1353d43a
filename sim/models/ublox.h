/*
 * Model of a u-blox GNSS receiver on UART1 (u-blox M10 defaults; the M8
 * legacy configuration messages are understood too).
 *
 * References: u-blox 8 / M8 Receiver Description incl. Protocol
 * Specification (UBX-13003221): UBX frame and Fletcher checksum (section
 * 32.4), NAV-PVT (32.17.15.1), CFG-PRT, CFG-RATE, CFG-MSG, ACK-ACK/NAK;
 * u-blox M10 SPG 5.10 Interface Description (UBX-21035062): CFG-VALSET and
 * the keys CFG-UART1-BAUDRATE (0x40520001), CFG-UART1OUTPROT-UBX/NMEA
 * (0x10740001/2), CFG-MSGOUT-UBX_NAV_PVT_UART1 (0x20910007), CFG-RATE-MEAS
 * (0x30210001); NMEA 0183 v4.10 GGA and RMC.
 *
 * Power-on state (M10): 38400 baud, NMEA GGA and RMC at 1 Hz, UBX output
 * on but no UBX message enabled. A valid CFG message (good checksum) is
 * applied and answered with ACK-ACK at the old baud, then the new baud
 * takes effect. Solutions come from the physics truth plus a first-order
 * Gauss-Markov position error (the slow wander of a real fix) and white
 * velocity noise, with the accuracies the receiver would report.
 */
#ifndef SIM_UBLOX_H
#define SIM_UBLOX_H

#include <stdbool.h>
#include <stdint.h>

#include "rng.h"
#include "uart_wire.h"

typedef struct {
    double lat_deg, lon_deg, height_m; /* true position (ellipsoid height) */
    double vel_ned[3];                 /* true velocity, m/s */
} ublox_truth;

typedef struct {
    uart_wire out;        /* receiver -> board, at the receiver's baud */
    uint32_t baud;        /* receiver's UART1 baud */
    uint32_t pending_baud;/* applied once the ACK left the wire */
    bool out_ubx, out_nmea;
    uint8_t pvt_rate;     /* NAV-PVT every n navigation epochs, 0 = off */
    uint16_t meas_ms;     /* navigation period */
    uint64_t next_epoch_us;
    uint32_t epoch_count;
    /* parser of board -> receiver bytes */
    uint8_t rx[520];
    uint16_t rx_n;
    uint16_t rx_need;
    /* noise */
    sim_rng rng;
    double err_n, err_e, err_d;  /* Gauss-Markov position error, m */
    double sigma_h, sigma_v, sigma_vel, tau_s;
    double geoid_sep_m;           /* height - hMSL */
    /* faults */
    bool silent;                 /* gps_loss: no output at all */
    bool no_fix;                 /* gps_loss mode=nofix: messages with fixType 0 */
    double glitch_n, glitch_e;   /* gps_glitch: position jump, m */
    bool bad_checksum;           /* gps_glitch bad_checksum=1 */
    /* configuration of the part */
    uint32_t power_on_baud;
    bool nmea_only;              /* ignores UBX input, never outputs UBX */
    /* counters */
    uint32_t cfg_acked, cfg_naked, rx_bad_checksum, pvt_sent, nmea_sent;
} ublox_model;

void ublox_init(ublox_model *m, uint64_t seed, double sigma_h, double sigma_v, double sigma_vel);
/* Power-on defaults (board power-on or brown-out; a firmware-only reset
 * does not reset the receiver). */
void ublox_power_on(ublox_model *m, uint64_t now_us);
/* Bytes the board sent to the receiver (already at the receiver's baud). */
void ublox_rx(ublox_model *m, uint64_t now_us, const uint8_t *b, size_t n);
/* Emits the epochs due by now_us into m->out. */
void ublox_tick(ublox_model *m, uint64_t now_us, const ublox_truth *t);
/* Applies a baud change requested by a CFG once its ACK has left. */
void ublox_after_drain(ublox_model *m);

#endif
