/*
 * Register-level model of the TDK ICM-42688-P on SPI (DS-000347 rev 1.x).
 *
 * Models user bank 0 as the chip has it: reset values, read/write and
 * read-only registers, address auto-increment in bursts, the big-endian
 * data registers refreshed at the output data rate (ODR), INT_STATUS with
 * DATA_RDY cleared on read, soft reset, and the power modes (data reads
 * -32768 while a sensor is off). The engine latches a new sample at each
 * ODR tick from the physics truth (with noise and bias) and raises INT1.
 */
#ifndef SIM_ICM42688_H
#define SIM_ICM42688_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rng.h"
#include "simmath.h"

/* DS-000347 section 14 (register map, user bank 0). */
#define ICM_REG_DEVICE_CONFIG 0x11u
#define ICM_REG_INT_CONFIG 0x14u
#define ICM_REG_TEMP_DATA1 0x1Du
#define ICM_REG_ACCEL_DATA_X1 0x1Fu
#define ICM_REG_GYRO_DATA_X1 0x25u
#define ICM_REG_INT_STATUS 0x2Du
#define ICM_REG_PWR_MGMT0 0x4Eu
#define ICM_REG_GYRO_CONFIG0 0x4Fu
#define ICM_REG_ACCEL_CONFIG0 0x50u
#define ICM_REG_INT_CONFIG1 0x64u
#define ICM_REG_INT_SOURCE0 0x65u
#define ICM_REG_WHO_AM_I 0x75u
#define ICM_REG_BANK_SEL 0x76u
#define ICM_WHO_AM_I_VALUE 0x47u /* section 14.33 */
#define ICM_INT_STATUS_DATA_RDY 0x08u /* section 14.13, bit 3 */
#define ICM_INT_SOURCE0_DRDY_INT1 0x08u /* section 14.48, UI_DRDY_INT1_EN */

typedef struct {
    uint8_t bank0[128];
    uint8_t bank_other[4][128]; /* banks 1-4: stored, not interpreted */
    uint8_t bank;
    uint64_t next_sample_us;   /* time of the next ODR tick */
    uint64_t reset_until_us;   /* soft reset in progress until then */
    uint64_t gyro_on_us;       /* gyro valid from (start-up time after LN) */
    uint32_t period_us;        /* current ODR period, 0 = no sensor running */
    double accel_bias[3], gyro_bias[3];
    double accel_noise, gyro_noise;
    sim_rng rng;
    bool absent;   /* fault: nobody answers on MISO (reads 0x00) */
    bool stuck;    /* fault: data registers frozen */
    uint32_t reads, writes, samples;
} icm_model;

void icm_init(icm_model *m, uint64_t seed, double accel_noise, double gyro_noise,
              double accel_bias_max, double gyro_bias_max);
/* Power-on reset of the register file (the engine calls it at board reset:
 * the chip shares the board's supply only for a brown-out or power-on). */
void icm_power_on(icm_model *m, uint64_t now_us);
/* One SPI transaction with CS asserted: tx[0] is R/W|address. */
void icm_xfer(icm_model *m, uint64_t now_us, const uint8_t *tx, uint8_t *rx, size_t n);
/* If an ODR tick is due at or before now_us, latches a sample from the
 * truth (specific force m/s^2, rates rad/s in the sensor frame, degC) at
 * the earliest such tick, sets *t_edge to its time and returns 1 if INT1
 * rises for it, 2 if not (data-ready not routed, or the chip is absent);
 * 0 if no tick is due. Call until it returns 0. */
int icm_tick(icm_model *m, uint64_t now_us, const double f_body[3], const double w_body[3],
             double temp_c, uint64_t *t_edge);
/* INT1 routed to data-ready? (INT_SOURCE0 bit 3) */
bool icm_drdy_enabled(const icm_model *m);

#endif
