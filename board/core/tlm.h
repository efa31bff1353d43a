/*
 * Telemetry scheduler: one rate per telemetry message id (CONFIG_STREAMS),
 * defaults from the catalogue's rate_hz. Pure: no HAL, no I/O; the app asks
 * it whether a stream is due and sends (or drops and counts) the frame.
 *
 * Periodic streams (STATUS, RPM, POWER, OUTPUTS, RC_INPUT) use tlm_due();
 * sample streams (IMU, IMU_BATCH, GPS, RANGE, LOADCELL) call tlm_take() with
 * the sample's own timestamp, which decimates a faster sensor to the
 * configured rate and passes every sample when the rates are equal
 * (a sample up to 1/16 period early still counts as on time).
 */
#ifndef TLM_H
#define TLM_H

#include <stdbool.h>
#include <stdint.h>

#define TLM_FIRST_ID 0x10u /* STATUS */
#define TLM_LAST_ID 0x19u  /* RC_INPUT */
#define TLM_COUNT (TLM_LAST_ID - TLM_FIRST_ID + 1u)

void tlm_init(void);
/* CONFIG_STREAMS. Returns 0, or -1 with *bad_field (0 msg_id not a
 * telemetry stream, 1 rate above the stream's maximum). */
int tlm_set_rate(uint8_t msg_id, uint16_t rate_hz, uint8_t *bad_field);
/* The rate in force (IMU: follows the ODR until CONFIG_STREAMS sets it). */
uint16_t tlm_rate(uint8_t msg_id);
/* CONFIG_IMU accepted: the IMU stream's default rate is the ODR (capped
 * at 1000 Hz, the single-sample stream's maximum). */
void tlm_set_imu_odr(uint16_t odr_hz);
/* Periodic stream: true when due at now_us (and schedules the next one). */
bool tlm_due(uint8_t msg_id, uint64_t now_us);
/* Sample stream: true when the sample taken at t_us should be sent. */
bool tlm_take(uint8_t msg_id, uint64_t t_us);
/* Earliest time a periodic stream (STATUS, RPM, POWER, OUTPUTS, RC_INPUT)
 * is due; 0 if one has not started (due at once); UINT64_MAX if all are off.
 * Sample streams follow their samples, which wake the loop themselves. */
uint64_t tlm_next_due_us(void);

#endif /* TLM_H */
