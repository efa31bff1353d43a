/*
 * TDK ICM-42688-P over SPI; see imu_icm42688.h.
 *
 * Register addresses and fields: DS-000347 rev 1.7, chapters "Register
 * Map" (user bank 0) and "User Bank 0 Register Map - Descriptions" (cited
 * below as "bank 0 descriptions", by register name); SPI protocol (bit 7
 * of the first byte = read, address auto-increment on bursts): chapter
 * "Serial Interface Considerations".
 */
#include "imu_icm42688.h"

#include <string.h>

/* User bank 0 registers (DS-000347 "Register Map"). */
#define REG_DEVICE_CONFIG 0x11u   /* bit0 SOFT_RESET_CONFIG */
#define REG_INT_CONFIG 0x14u      /* bit2 INT1_MODE (0 pulsed), bit1 INT1_DRIVE_CIRCUIT (1 push-pull), bit0 INT1_POLARITY (1 high) */
#define REG_TEMP_DATA1 0x1Du      /* TEMP_DATA1..GYRO_DATA_Z0: 0x1D..0x2A, 14 bytes, big-endian */
#define REG_INT_STATUS 0x2Du
#define REG_PWR_MGMT0 0x4Eu       /* bits3:2 GYRO_MODE, bits1:0 ACCEL_MODE (11 = low noise) */
#define REG_GYRO_CONFIG0 0x4Fu    /* bits7:5 GYRO_FS_SEL (000 = +-2000 dps), bits3:0 GYRO_ODR */
#define REG_ACCEL_CONFIG0 0x50u   /* bits7:5 ACCEL_FS_SEL (000 = +-16 g), bits3:0 ACCEL_ODR */
#define REG_INT_CONFIG1 0x64u     /* bit4 INT_ASYNC_RESET: must be cleared for INT1/INT2 to work */
#define REG_INT_SOURCE0 0x65u     /* bit3 UI_DRDY_INT1_EN */
#define REG_WHO_AM_I 0x75u
#define REG_BANK_SEL 0x76u

#define SPI_READ 0x80u

#define VAL_SOFT_RESET 0x01u
#define VAL_INT_CONFIG 0x03u      /* INT1 pulsed, push-pull, active high */
#define VAL_INT_CONFIG1 0x00u     /* INT_TPULSE_DURATION 100 us, INT_ASYNC_RESET 0 */
#define VAL_INT_CONFIG1_FAST 0x60u /* ODR >= 4 kHz: 8 us pulses, de-assert disabled (bank 0 descriptions, INT_CONFIG1) */
#define VAL_INT_SOURCE0 0x08u     /* data-ready to INT1 only */
#define VAL_PWR_LN 0x0Fu          /* gyro and accel low-noise mode, temperature on */
#define FS_GYRO_2000 (0u << 5)
#define FS_ACCEL_16G (0u << 5)

/* Bank 0 descriptions, DEVICE_CONFIG: wait 1 ms after a soft reset;
 * PWR_MGMT0: no register writes for 200 us after turning sensors on;
 * table 1 (gyroscope specifications): start-up time from sleep 30 ms (we
 * allow 45). */
#define T_SOFT_RESET_US 1000u
#define T_GYRO_STARTUP_US 45000u

#define DATA_LEN 14u  /* TEMP_DATA1..GYRO_DATA_Z0 */
#define BURST_LEN 17u /* ..TMST_FSYNCH, TMST_FSYNCL, INT_STATUS (read clears it) */

typedef struct {
    uint16_t hz;
    uint8_t code; /* GYRO_ODR / ACCEL_ODR field, bank 0 descriptions (GYRO_CONFIG0, ACCEL_CONFIG0) */
} odr_code;

/* 8 kHz (code 0x03) is left out on purpose: this driver reads one register
 * burst per data-ready edge, and a main loop that can be held for tens of
 * microseconds (an HX711 read) or, in the emulator, runs on a 250 us pass
 * grid would drop every other sample, so IMU_BATCH (8 consecutive samples)
 * would never fill. 8 kHz needs FIFO reads; until then CONFIG_IMU 8000 is
 * refused (NACK OUT_OF_RANGE) instead of silently sending nothing. */
static const odr_code k_odr[] = {
    {4000, 0x04}, {2000, 0x05}, {1000, 0x06},
    {200, 0x07},  {100, 0x08},  {500, 0x0F},
};

static int odr_lookup(uint16_t hz)
{
    for (unsigned i = 0; i < sizeof k_odr / sizeof k_odr[0]; i++) {
        if (k_odr[i].hz == hz) {
            return k_odr[i].code;
        }
    }
    return -1;
}

bool imu_odr_supported(uint16_t odr_hz) { return odr_lookup(odr_hz) >= 0; }

static int reg_write(imu_dev *d, uint8_t reg, uint8_t val)
{
    uint8_t tx[2] = {(uint8_t)(reg & 0x7Fu), val};
    int r = d->cfg.spi->xfer(d->cfg.spi, tx, NULL, sizeof tx);
    if (r != HAL_OK) {
        d->cnt.bus_errors++;
    }
    return r;
}

static int reg_read(imu_dev *d, uint8_t reg, uint8_t *dst, size_t n)
{
    uint8_t tx[1 + BURST_LEN];
    uint8_t rx[1 + BURST_LEN];
    if (n > BURST_LEN) {
        return HAL_ERR_ARG;
    }
    memset(tx, 0, sizeof tx);
    tx[0] = (uint8_t)(reg | SPI_READ);
    int r = d->cfg.spi->xfer(d->cfg.spi, tx, rx, n + 1u);
    if (r != HAL_OK) {
        d->cnt.bus_errors++;
        return r;
    }
    memcpy(dst, rx + 1, n);
    return HAL_OK;
}

static void enter(imu_dev *d, imu_state st, uint32_t now_us)
{
    d->state = st;
    d->t_state_us = now_us;
}

void imu_init(imu_dev *d, const imu_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.odr_hz == 0 || !imu_odr_supported(d->cfg.odr_hz)) {
        d->cfg.odr_hz = 1000;
    }
    if (d->cfg.stale_us == 0) {
        d->cfg.stale_us = 20000;
    }
    d->health = DRV_HEALTH_INIT;
    enter(d, IMU_ST_PROBE, now_us);
}

int imu_set_odr(imu_dev *d, uint16_t odr_hz, uint32_t now_us)
{
    if (!imu_odr_supported(odr_hz)) {
        return HAL_ERR_ARG;
    }
    d->cfg.odr_hz = odr_hz;
    if (d->state == IMU_ST_RUN || d->state == IMU_ST_STARTUP_WAIT) {
        enter(d, IMU_ST_CONFIGURE, now_us);
    }
    return HAL_OK;
}

static void fail_probe(imu_dev *d, drv_health h, uint32_t now_us)
{
    d->health = h;
    enter(d, IMU_ST_RETRY_WAIT, now_us);
}

static void probe(imu_dev *d, uint32_t now_us)
{
    uint8_t id = 0;
    d->cnt.probes++;
    if (reg_read(d, REG_WHO_AM_I, &id, 1) != HAL_OK) {
        fail_probe(d, DRV_HEALTH_BUS_ERROR, now_us);
        return;
    }
    d->who_am_i = id;
    if (id == 0x00u || id == 0xFFu) {
        fail_probe(d, DRV_HEALTH_ABSENT, now_us);
        return;
    }
    if (id != IMU_WHO_AM_I_ICM42688P) {
        fail_probe(d, DRV_HEALTH_WRONG_ID, now_us);
        return;
    }
    d->present = true;
    if (reg_write(d, REG_BANK_SEL, 0) != HAL_OK || reg_write(d, REG_DEVICE_CONFIG, VAL_SOFT_RESET) != HAL_OK) {
        fail_probe(d, DRV_HEALTH_BUS_ERROR, now_us);
        return;
    }
    enter(d, IMU_ST_RESET_WAIT, now_us);
}

static void configure(imu_dev *d, uint32_t now_us)
{
    uint8_t odr = (uint8_t)odr_lookup(d->cfg.odr_hz);
    const uint8_t seq[][2] = {
        {REG_BANK_SEL, 0},
        {REG_PWR_MGMT0, 0x00},   /* sensors off while their configuration changes */
        {REG_INT_CONFIG, VAL_INT_CONFIG},
        {REG_INT_CONFIG1, d->cfg.odr_hz >= 4000u ? VAL_INT_CONFIG1_FAST : VAL_INT_CONFIG1},
        {REG_INT_SOURCE0, VAL_INT_SOURCE0},
        {REG_GYRO_CONFIG0, (uint8_t)(FS_GYRO_2000 | odr)},
        {REG_ACCEL_CONFIG0, (uint8_t)(FS_ACCEL_16G | odr)},
        {REG_PWR_MGMT0, VAL_PWR_LN},
    };
    for (unsigned i = 0; i < sizeof seq / sizeof seq[0]; i++) {
        if (reg_write(d, seq[i][0], seq[i][1]) != HAL_OK) {
            fail_probe(d, DRV_HEALTH_BUS_ERROR, now_us);
            return;
        }
    }
    /* Read back the settings that decide the scale of every sample. */
    uint8_t back[2] = {0, 0};
    if (reg_read(d, REG_GYRO_CONFIG0, back, 2) != HAL_OK) {
        fail_probe(d, DRV_HEALTH_BUS_ERROR, now_us);
        return;
    }
    if (back[0] != (uint8_t)(FS_GYRO_2000 | odr) || back[1] != (uint8_t)(FS_ACCEL_16G | odr)) {
        /* The chip did not keep its configuration: treat as a failed probe. */
        d->cnt.no_answer++;
        fail_probe(d, DRV_HEALTH_BUS_ERROR, now_us);
        return;
    }
    enter(d, IMU_ST_STARTUP_WAIT, now_us);
}

static void check_stale(imu_dev *d, uint32_t now_us)
{
    if (drv_elapsed_us(now_us, d->t_valid_us) > d->cfg.stale_us && d->health != DRV_HEALTH_STALE) {
        d->health = DRV_HEALTH_STALE;
        d->cnt.stale++;
    }
}

static bool run(imu_dev *d, uint32_t now_us)
{
    hal_edge e[CFG_DRV_MAX_EDGES_PER_POLL];
    size_t n = hal_edges_read(d->cfg.drdy, e, CFG_DRV_MAX_EDGES_PER_POLL);
    d->cnt.edge_overruns = hal_edges_overruns(d->cfg.drdy);
    size_t rising = 0;
    uint32_t t_edge = 0;
    for (size_t i = 0; i < n; i++) {
        if (e[i].rising) {
            rising++;
            t_edge = e[i].t_us;
        }
    }
    if (rising == 0) {
        check_stale(d, now_us);
        return false;
    }
    d->cnt.missed += (uint32_t)(rising - 1u);
    uint8_t b[BURST_LEN];
    if (reg_read(d, REG_TEMP_DATA1, b, BURST_LEN) != HAL_OK) {
        check_stale(d, now_us);
        return false;
    }
    bool all00 = true, allff = true;
    for (unsigned i = 0; i < DATA_LEN; i++) {
        all00 = all00 && b[i] == 0x00u;
        allff = allff && b[i] == 0xFFu;
    }
    if (all00 || allff) {
        d->cnt.no_answer++;
        check_stale(d, now_us);
        return false;
    }
    if (memcmp(b, d->last_burst, DATA_LEN) == 0) {
        if (d->same_count < 0xFFFFu) {
            d->same_count++;
        }
    } else {
        d->same_count = 0;
        memcpy(d->last_burst, b, DATA_LEN);
    }
    d->t_valid_us = now_us;
    if (d->same_count + 1u >= CFG_IMU_STUCK_SAMPLES) {
        if (d->health != DRV_HEALTH_STUCK) {
            d->cnt.stuck++;
        }
        d->health = DRV_HEALTH_STUCK;
    } else {
        d->health = DRV_HEALTH_OK;
    }
    /* Big-endian pairs (INTF_CONFIG0 SENSOR_DATA_ENDIAN reset value 1). */
    d->sample.t_us = t_edge;
    d->sample.temp = (int16_t)(uint16_t)((b[0] << 8) | b[1]);
    for (unsigned k = 0; k < 3; k++) {
        d->sample.accel[k] = (int16_t)(uint16_t)((b[2 + 2 * k] << 8) | b[3 + 2 * k]);
        d->sample.gyro[k] = (int16_t)(uint16_t)((b[8 + 2 * k] << 8) | b[9 + 2 * k]);
    }
    d->cnt.samples++;
    return true;
}

bool imu_poll(imu_dev *d, uint32_t now_us)
{
    if (d->cfg.spi == NULL) {
        d->health = DRV_HEALTH_ABSENT; /* no bus on this board */
        return false;
    }
    switch (d->state) {
    case IMU_ST_PROBE:
        probe(d, now_us);
        return false;
    case IMU_ST_RETRY_WAIT:
        if (drv_elapsed_us(now_us, d->t_state_us) >= CFG_IMU_PROBE_RETRY_US) {
            enter(d, IMU_ST_PROBE, now_us);
        }
        return false;
    case IMU_ST_RESET_WAIT:
        if (drv_elapsed_us(now_us, d->t_state_us) >= T_SOFT_RESET_US) {
            enter(d, IMU_ST_CONFIGURE, now_us);
        }
        return false;
    case IMU_ST_CONFIGURE:
        configure(d, now_us);
        return false;
    case IMU_ST_STARTUP_WAIT:
        if (drv_elapsed_us(now_us, d->t_state_us) >= T_GYRO_STARTUP_US) {
            /* Drop data-ready edges of the start-up period: not valid data. */
            hal_edge e[CFG_DRV_MAX_EDGES_PER_POLL];
            for (unsigned k = 0; k < 4u; k++) {
                if (hal_edges_read(d->cfg.drdy, e, CFG_DRV_MAX_EDGES_PER_POLL) < CFG_DRV_MAX_EDGES_PER_POLL) {
                    break;
                }
            }
            d->t_valid_us = now_us;
            d->same_count = 0;
            memset(d->last_burst, 0, sizeof d->last_burst);
            enter(d, IMU_ST_RUN, now_us);
        }
        return false;
    case IMU_ST_RUN:
        return run(d, now_us);
    }
    return false;
}

uint32_t imu_errors(const imu_dev *d)
{
    return d->cnt.no_answer + d->cnt.bus_errors + d->cnt.stale + d->cnt.stuck;
}
