#include "icm42688.h"

#include <math.h>
#include <string.h>

/* Sensitivity by full-scale select (DS-000347 tables 1 and 2). */
static const double accel_lsb_per_g[4] = {2048.0, 4096.0, 8192.0, 16384.0};  /* 16, 8, 4, 2 g */
static const double gyro_lsb_per_dps[8] = {16.4, 32.8, 65.5, 131.0, 262.0, 524.3, 1048.6, 2097.2};
#define ICM_G 9.80665
#define ICM_TEMP_LSB_PER_C 132.48 /* section 14.5: TEMP_DATA / 132.48 + 25 */
#define ICM_GYRO_STARTUP_US 30000u /* section 3.1, gyroscope start-up time 30 ms */
#define ICM_SOFT_RESET_US 1000u    /* section 14.2: wait 1 ms after SOFT_RESET_CONFIG */

/* ODR field (GYRO_CONFIG0/ACCEL_CONFIG0 bits 3:0, sections 14.37/14.38) to period. */
static uint32_t odr_period_us(uint8_t code)
{
    switch (code & 0x0Fu) {
    case 1: return 31;    /* 32 kHz */
    case 2: return 63;    /* 16 kHz */
    case 3: return 125;   /* 8 kHz */
    case 4: return 250;   /* 4 kHz */
    case 5: return 500;   /* 2 kHz */
    case 6: return 1000;  /* 1 kHz (reset value) */
    case 7: return 5000;  /* 200 Hz */
    case 8: return 10000; /* 100 Hz */
    case 9: return 20000; /* 50 Hz */
    case 10: return 40000;  /* 25 Hz */
    case 11: return 80000;  /* 12.5 Hz */
    case 15: return 2000;   /* 500 Hz */
    default: return 1000;
    }
}

static void reset_registers(icm_model *m)
{
    memset(m->bank0, 0, sizeof m->bank0);
    memset(m->bank_other, 0, sizeof m->bank_other);
    m->bank = 0;
    /* Reset values, section 14 */
    m->bank0[ICM_REG_INT_CONFIG] = 0x00;
    m->bank0[ICM_REG_GYRO_CONFIG0] = 0x06;
    m->bank0[ICM_REG_ACCEL_CONFIG0] = 0x06;
    m->bank0[0x51] = 0x11; /* GYRO_ACCEL_CONFIG0 */
    m->bank0[ICM_REG_INT_CONFIG1] = 0x10;
    m->bank0[ICM_REG_INT_SOURCE0] = 0x10; /* RESET_DONE_INT1_EN */
    m->bank0[ICM_REG_WHO_AM_I] = ICM_WHO_AM_I_VALUE;
    m->bank0[ICM_REG_INT_STATUS] = 0x10; /* RESET_DONE */
    /* Sensors off: data registers read -32768 (section 14.6-14.11). */
    for (uint8_t r = ICM_REG_TEMP_DATA1; r < ICM_REG_GYRO_DATA_X1 + 6u; r += 2) {
        m->bank0[r] = 0x80;
        m->bank0[r + 1u] = 0x00;
    }
    m->period_us = 0;
}

void icm_init(icm_model *m, uint64_t seed, double accel_noise, double gyro_noise,
              double accel_bias_max, double gyro_bias_max)
{
    memset(m, 0, sizeof *m);
    sim_rng_seed(&m->rng, seed, 0x1C4u);
    for (int i = 0; i < 3; i++) {
        m->accel_bias[i] = accel_bias_max * (2.0 * sim_rng_uniform(&m->rng) - 1.0);
        m->gyro_bias[i] = gyro_bias_max * (2.0 * sim_rng_uniform(&m->rng) - 1.0);
    }
    m->accel_noise = accel_noise;
    m->gyro_noise = gyro_noise;
    reset_registers(m);
}

void icm_power_on(icm_model *m, uint64_t now_us)
{
    reset_registers(m);
    m->reset_until_us = now_us + ICM_SOFT_RESET_US;
    m->next_sample_us = 0;
}

static void update_modes(icm_model *m, uint64_t now_us, uint8_t old_pwr)
{
    uint8_t pwr = m->bank0[ICM_REG_PWR_MGMT0];
    uint8_t gyro_mode = (uint8_t)((pwr >> 2) & 3u);
    uint8_t accel_mode = (uint8_t)(pwr & 3u);
    bool running = gyro_mode == 3u || accel_mode >= 2u;
    if (gyro_mode == 3u && ((old_pwr >> 2) & 3u) != 3u) {
        m->gyro_on_us = now_us + ICM_GYRO_STARTUP_US;
    }
    uint32_t p = running ? odr_period_us(m->bank0[gyro_mode == 3u ? ICM_REG_GYRO_CONFIG0 : ICM_REG_ACCEL_CONFIG0])
                         : 0u;
    if (p != m->period_us) {
        m->period_us = p;
        m->next_sample_us = p ? now_us + p : 0;
    }
}

static void write_reg(icm_model *m, uint64_t now_us, uint8_t addr, uint8_t v)
{
    m->writes++;
    if (addr == ICM_REG_BANK_SEL) {
        m->bank = v & 7u;
        return;
    }
    if (m->bank != 0) {
        if (m->bank <= 4) {
            m->bank_other[m->bank - 1][addr] = v;
        }
        return;
    }
    switch (addr) {
    case ICM_REG_WHO_AM_I:
    case ICM_REG_INT_STATUS:
        return; /* read-only */
    case ICM_REG_DEVICE_CONFIG:
        if (v & 1u) { /* SOFT_RESET_CONFIG */
            reset_registers(m);
            m->reset_until_us = now_us + ICM_SOFT_RESET_US;
            m->next_sample_us = 0;
            return;
        }
        m->bank0[addr] = v;
        return;
    default:
        if (addr >= ICM_REG_TEMP_DATA1 && addr < ICM_REG_GYRO_DATA_X1 + 6u) {
            return; /* data registers are read-only */
        }
        {
            uint8_t old_pwr = m->bank0[ICM_REG_PWR_MGMT0];
            m->bank0[addr] = v;
            if (addr == ICM_REG_PWR_MGMT0 || addr == ICM_REG_GYRO_CONFIG0 || addr == ICM_REG_ACCEL_CONFIG0) {
                update_modes(m, now_us, old_pwr);
            }
        }
        return;
    }
}

static uint8_t read_reg(icm_model *m, uint8_t addr)
{
    m->reads++;
    if (addr == ICM_REG_BANK_SEL) {
        return m->bank;
    }
    if (m->bank != 0) {
        if (addr == ICM_REG_WHO_AM_I) {
            return ICM_WHO_AM_I_VALUE; /* WHO_AM_I is readable from every bank */
        }
        return m->bank <= 4 ? m->bank_other[m->bank - 1][addr] : 0u;
    }
    uint8_t v = m->bank0[addr];
    if (addr == ICM_REG_INT_STATUS) {
        m->bank0[addr] = 0; /* cleared on read (INT_CONFIG1 default) */
    }
    return v;
}

void icm_xfer(icm_model *m, uint64_t now_us, const uint8_t *tx, uint8_t *rx, size_t n)
{
    if (n == 0) {
        return;
    }
    if (m->absent || now_us < m->reset_until_us) {
        /* MISO not driven: the pull-down on the board reads 0x00. During the
         * 1 ms after a soft reset the serial interface does not answer. */
        if (rx) {
            memset(rx, 0, n);
        }
        return;
    }
    bool rd = (tx[0] & 0x80u) != 0;
    uint8_t addr = tx[0] & 0x7Fu;
    if (rx) {
        rx[0] = 0;
    }
    if (rd && rx && m->bank == 0 && (size_t)addr + n - 1u <= sizeof m->bank0 &&
        !(addr <= ICM_REG_BANK_SEL && ICM_REG_BANK_SEL < addr + n - 1u)) {
        /* a burst that neither wraps nor holds the bank register (the data
         * block of every sample, TEMP_DATA1 to INT_STATUS): each register
         * read once, so one copy, then INT_STATUS's clear-on-read */
        memcpy(rx + 1, m->bank0 + addr, n - 1u);
        if (addr <= ICM_REG_INT_STATUS && ICM_REG_INT_STATUS < addr + n - 1u) {
            m->bank0[ICM_REG_INT_STATUS] = 0;
        }
        m->reads += (uint32_t)(n - 1u);
        return;
    }
    if (rd && rx && m->bank == 0) {
        /* the burst read of every sample (issue 15): read_reg's bank-0 path
         * with the count kept in a local (stores through rx may alias the
         * model, so the compiler would reload it per byte) */
        for (size_t i = 1; i < n; i++) {
            uint8_t v = addr == ICM_REG_BANK_SEL ? m->bank : m->bank0[addr];
            if (addr == ICM_REG_INT_STATUS) {
                m->bank0[addr] = 0; /* cleared on read (INT_CONFIG1 default) */
            }
            rx[i] = v;
            addr = (uint8_t)((addr + 1u) & 0x7Fu);
        }
        m->reads += (uint32_t)(n - 1u);
        return;
    }
    for (size_t i = 1; i < n; i++) {
        if (rd) {
            uint8_t v = read_reg(m, addr);
            if (rx) {
                rx[i] = v;
            }
        } else {
            write_reg(m, now_us, addr, tx[i]);
            if (rx) {
                rx[i] = 0;
            }
            if (addr == ICM_REG_DEVICE_CONFIG && (tx[i] & 1u)) {
                /* the rest of a burst after a soft reset is lost */
                if (rx) {
                    memset(rx + i + 1, 0, n - i - 1);
                }
                return;
            }
        }
        addr = (uint8_t)((addr + 1u) & 0x7Fu);
    }
}

bool icm_drdy_enabled(const icm_model *m)
{
    return (m->bank0[ICM_REG_INT_SOURCE0] & ICM_INT_SOURCE0_DRDY_INT1) != 0;
}

static int16_t sat16(double v)
{
    if (v > 32767.0) {
        return 32767;
    }
    if (v < -32768.0) {
        return -32768;
    }
    return (int16_t)lrint(v);
}

static void put16(uint8_t *p, int16_t v)
{
    p[0] = (uint8_t)((uint16_t)v >> 8);
    p[1] = (uint8_t)((uint16_t)v & 0xFFu);
}

int icm_tick(icm_model *m, uint64_t now_us, const double f_body[3], const double w_body[3],
             double temp_c, uint64_t *t_edge)
{
    if (m->period_us == 0 || m->next_sample_us == 0 || m->next_sample_us > now_us) {
        return 0;
    }
    uint64_t t = m->next_sample_us;
    m->next_sample_us += m->period_us;
    if (m->next_sample_us + 64u * m->period_us < now_us) {
        m->next_sample_us = now_us + m->period_us; /* far behind: skip rather than burst */
    }
    *t_edge = t;
    m->samples++;
    if (m->absent) {
        return 2; /* no INT1 either */
    }
    if (!m->stuck) {
        uint8_t pwr = m->bank0[ICM_REG_PWR_MGMT0];
        bool accel_on = (pwr & 3u) >= 2u;
        bool gyro_on = ((pwr >> 2) & 3u) == 3u && t >= m->gyro_on_us;
        double als = accel_lsb_per_g[(m->bank0[ICM_REG_ACCEL_CONFIG0] >> 5) & 3u] / ICM_G;
        double gls = gyro_lsb_per_dps[(m->bank0[ICM_REG_GYRO_CONFIG0] >> 5) & 7u] * (180.0 / SIM_PI);
        for (int i = 0; i < 3; i++) {
            double a = f_body[i] + m->accel_bias[i] + m->accel_noise * sim_rng_normal(&m->rng);
            double g = w_body[i] + m->gyro_bias[i] + m->gyro_noise * sim_rng_normal(&m->rng);
            put16(&m->bank0[ICM_REG_ACCEL_DATA_X1 + 2 * i], accel_on ? sat16(a * als) : (int16_t)-32768);
            put16(&m->bank0[ICM_REG_GYRO_DATA_X1 + 2 * i], gyro_on ? sat16(g * gls) : (int16_t)-32768);
        }
        double tc = temp_c + 0.05 * sim_rng_normal(&m->rng);
        put16(&m->bank0[ICM_REG_TEMP_DATA1],
              (accel_on || gyro_on) ? sat16((tc - 25.0) * ICM_TEMP_LSB_PER_C) : (int16_t)-32768);
    }
    m->bank0[ICM_REG_INT_STATUS] |= ICM_INT_STATUS_DATA_RDY;
    return icm_drdy_enabled(m) ? 1 : 2;
}
