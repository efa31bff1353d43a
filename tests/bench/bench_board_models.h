/* Device models for the board benchmarks: the bytes, edges and pins the
 * real parts produce, at the rates of "full telemetry" (issue 3): IMU
 * 1 kHz (ICM-42688-P registers over SPI plus data-ready edges), u-blox
 * NAV-PVT at 10 Hz, MaxBotix serial at 20 Hz, two HX711 at 80 Hz (bit-level
 * GPIO model), two RPM sensors, battery on the ADC. */
#ifndef BENCH_BOARD_MODELS_H
#define BENCH_BOARD_MODELS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Called from inside every device-model callback (SPI transfer, HX711
 * pins), that is from inside app_poll: a benchmark can play an interrupt
 * that puts bytes into a ring at a given moment of a pass. NULL: none. */
extern void (*bm_irq_hook)(void);

/* Attaches the models to the host port (after hp_power_on). */
void bm_attach(void);
/* Emits every event due up to board time now (call before each pass). */
void bm_advance(uint64_t now_us);

/* ---- the host side -------------------------------------------------- */
#include "proto_frame.h"

/* Encodes and injects one message on the host link. */
void bm_send(uint8_t id, const proto_msg_t *msg);
/* Drains the host link; returns the frames decoded. */
size_t bm_drain(void);
/* Frames received per id since bm_attach. */
uint32_t bm_count(uint8_t id);
/* The last STATUS received. */
const proto_status_t *bm_status(void);
/* Session, motors at their disarmed value, ARM: returns true if ACKed. */
bool bm_session_and_arm(void (*pass)(void));

#endif
