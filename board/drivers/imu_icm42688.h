/*
 * TDK InvenSense ICM-42688-P 6-axis IMU over SPI, sampled on data-ready.
 *
 * Datasheet: TDK DS-000347 "ICM-42688-P Datasheet" rev 1.x. Register
 * addresses and fields are in the .c file, each citing its chapter.
 *
 * Set-up (run by imu_poll as a state machine, never waiting): read WHO_AM_I
 * (0x47 expected; 0x00 or 0xFF = nobody answers -> ABSENT, any other value
 * -> WRONG_ID, retried every CFG_IMU_PROBE_RETRY_US), soft reset, wait 1 ms,
 * interrupt pin push-pull active-high pulsed, data-ready on INT1, gyro
 * +-2000 dps and accel +-16 g at the configured ODR (1 kHz default), both
 * in low-noise mode, wait for gyro start-up, then run.
 *
 * Running: on each data-ready edge (hal_edges_read(cfg->drdy)) the driver
 * reads TEMP, ACCEL and GYRO in one burst from TEMP_DATA1 (0x1D) through
 * INT_STATUS (0x2D, whose read clears the data-ready status), 17 bytes,
 * and stamps the sample with the edge's time. If several edges queued up since
 * the last poll, one burst is read (the registers hold only the latest
 * sample), stamped with the latest edge, and the others are counted in
 * cnt.missed. A burst whose 14 data bytes are all 0x00 or all 0xFF is a chip that stopped
 * answering (cnt.no_answer); no valid sample for cfg->stale_us -> STALE;
 * CFG_IMU_STUCK_SAMPLES identical bursts in a row -> STUCK. A later valid,
 * changing sample returns the health to OK.
 */
#ifndef IMU_ICM42688_H
#define IMU_ICM42688_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#ifndef CFG_IMU_PROBE_RETRY_US
#define CFG_IMU_PROBE_RETRY_US 100000u /* re-probe an absent/wrong chip every 100 ms */
#endif
#ifndef CFG_IMU_STUCK_SAMPLES
#define CFG_IMU_STUCK_SAMPLES 50u /* 50 ms of bit-identical 14-byte bursts at 1 kHz */
#endif

#define IMU_WHO_AM_I_ICM42688P 0x47u /* DS-000347 bank 0 descriptions: WHO_AM_I (0x75) reset value */

/* Scales of the raw counts at the ranges the driver sets (DS-000347 tables 1 and 2: sensitivity
 * scale factor; section 4.13 temperature sensor). */
#define IMU_ACCEL_LSB_PER_G 2048.0f  /* +-16 g */
#define IMU_GYRO_LSB_PER_DPS 16.4f   /* +-2000 dps */
#define IMU_TEMP_LSB_PER_DEGC 132.48f
#define IMU_TEMP_OFFSET_DEGC 25.0f

typedef struct {
    const hal_spi_dev *spi; /* chip select handled by the bus; NULL: none (ABSENT) */
    hal_edges_id drdy;      /* data-ready edges (INT1, rising) */
    uint16_t odr_hz;        /* 1000 default; 0 means 1000; see imu_odr_supported() */
    uint32_t stale_us;      /* no valid sample for this long -> STALE; 0 means 20000 */
} imu_cfg;

typedef struct {
    uint32_t t_us;    /* board time of the data-ready edge */
    int16_t accel[3]; /* x y z, IMU_ACCEL_LSB_PER_G */
    int16_t gyro[3];  /* x y z, IMU_GYRO_LSB_PER_DPS */
    int16_t temp;     /* raw: degC = temp / 132.48 + 25 */
} imu_sample;

typedef struct {
    uint32_t samples;    /* valid samples delivered */
    uint32_t missed;     /* data-ready edges with no read of their own */
    uint32_t no_answer;  /* bursts of all 0x00 / all 0xFF */
    uint32_t bus_errors; /* hal_spi_dev.xfer returned an error */
    uint32_t stale;      /* transitions into STALE */
    uint32_t stuck;      /* transitions into STUCK */
    uint32_t probes;     /* WHO_AM_I reads */
    uint32_t edge_overruns; /* hal_edges_overruns(drdy) at the last poll */
} imu_counters;

typedef enum {
    IMU_ST_PROBE = 0,
    IMU_ST_RESET_WAIT,
    IMU_ST_CONFIGURE,
    IMU_ST_STARTUP_WAIT,
    IMU_ST_RUN,
    IMU_ST_RETRY_WAIT,
} imu_state;

typedef struct {
    imu_cfg cfg;
    imu_state state;
    uint32_t t_state_us;   /* when the current wait started */
    uint32_t t_valid_us;   /* time of the last valid sample (or of run start) */
    uint8_t who_am_i;      /* last value read */
    uint8_t last_burst[14];
    uint16_t same_count;
    drv_health health;
    bool present;          /* WHO_AM_I matched at least once since init */
    imu_sample sample;
    imu_counters cnt;
} imu_dev;

/* Starts probing; the chip is configured by the following polls. */
void imu_init(imu_dev *d, const imu_cfg *cfg, uint32_t now_us);
/* Runs the set-up state machine or reads one sample; true if d->sample is new. */
bool imu_poll(imu_dev *d, uint32_t now_us);
/* Changes the output data rate (reconfigures the chip). Returns 0 or HAL_ERR_ARG. */
int imu_set_odr(imu_dev *d, uint16_t odr_hz, uint32_t now_us);
/* ODRs the chip offers that this driver programs: 100, 200, 500, 1000, 2000, 4000, 8000 Hz. */
bool imu_odr_supported(uint16_t odr_hz);
/* Sum of the error counters (for STATUS.imu_errors). */
uint32_t imu_errors(const imu_dev *d);

#endif /* IMU_ICM42688_H */
