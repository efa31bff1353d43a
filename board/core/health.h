/*
 * Sensors: owns the driver instances, polls them each pass, and turns
 * their verdicts into the catalogue's sensor_bit masks.
 *
 *   present: the sensor has produced valid data (IMU: answered WHO_AM_I)
 *            at least once since reset;
 *   healthy: its driver says DRV_HEALTH_OK now (fresh, valid, changing).
 *
 * A driver reporting ABSENT, WRONG_ID, STALE, STUCK or BUS_ERROR clears the
 * healthy bit at once. The safety pilot's takeover state (CONFIG_RC) lives
 * here too, next to the RC driver.
 */
#ifndef HEALTH_H
#define HEALTH_H

#include <stdbool.h>
#include <stdint.h>

#include "gps_ublox.h"
#include "hx711.h"
#include "imu_icm42688.h"
#include "power.h"
#include "rc_input.h"
#include "rpm.h"
#include "sonar_maxbotix.h"

/* sensor_bit numbers as masks */
#define HEALTH_IMU (1u << 0)
#define HEALTH_GPS (1u << 1)
#define HEALTH_RANGE (1u << 2)
#define HEALTH_RPM (1u << 3)
#define HEALTH_LOADCELL (1u << 4)
#define HEALTH_POWER (1u << 5)
#define HEALTH_RC (1u << 6)
#define HEALTH_CAN (1u << 7)
#define HEALTH_ALL 0x00FFu

#define HEALTH_LOADCELLS 2u
#define HEALTH_RPMS 2u

/* New samples from the last health_poll(), by sensor_bit; bit 8+ch for
 * load cell channel ch and 10+ch for RPM channel ch. */
#define HEALTH_NEW_LC(ch) (1u << (8u + (ch)))
#define HEALTH_NEW_RPM(ch) (1u << (10u + (ch)))

typedef struct {
    imu_dev imu;
    gps_dev gps;
    sonar_dev sonar;
    rpm_dev rpm[HEALTH_RPMS];
    hx711_dev hx[HEALTH_LOADCELLS];
    power_dev power;
    rc_dev rc;
} health_sensors;

/* The driver instances (read-only for everyone but this module). */
extern health_sensors health_dev;

void health_init(uint32_t now_us);
/* Polls every driver once; returns the new-sample bits. `between` (may be
 * NULL) runs after each driver whose poll can take tens of microseconds
 * (an HX711 read bit-bangs for about 50 us), so the caller can serve the
 * link in between. */
uint32_t health_poll(uint32_t now_us, bool can_healthy, void (*between)(void));

uint16_t health_present(void);
uint16_t health_healthy(void);
/* Bits whose healthy state changed in the last health_poll(). */
uint16_t health_changed(void);
/* Short name of a sensor bit number ("IMU", "GPS", ...). */
const char *health_sensor_name(unsigned bit);
/* Driver verdict behind a sensor bit (worst of a pair). */
drv_health health_verdict(unsigned bit);

/* CONFIG_RC. Returns 0 or -1 with *bad_field (0 protocol, 1 channel,
 * 2 threshold, 3 passthrough). */
int health_config_rc(uint8_t protocol, uint8_t takeover_channel, uint16_t threshold_us,
                     const uint8_t passthrough[8], uint8_t *bad_field, uint32_t now_us);
/* The pilot's switch hands the outputs to the pilot right now. */
bool health_takeover(void);
const uint8_t *health_passthrough(void);

/* Errors summed for STATUS. */
uint32_t health_loadcell_errors(void);

#endif /* HEALTH_H */
