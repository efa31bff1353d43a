/*
 * Output channels: configuration, validation, clamping and the choice of
 * what each pin drives (host, hold, failsafe, disarmed, pilot).
 *
 * out_command() and out_resolve() are pure (no HAL); out_init(), the
 * configuration calls and out_apply() drive the timers through the PWM
 * driver (board/drivers/pwm.h), whose clamp is the last line of defence.
 */
#ifndef OUT_H
#define OUT_H

#include <stdbool.h>
#include <stdint.h>

#include "hal.h"

#define OUT_CHANNELS CFG_PWM_CHANNELS

/* catalogue enum output_kind */
typedef enum {
    OUT_KIND_SERVO = 0,
    OUT_KIND_MOTOR = 1,
    OUT_KIND_DISABLED = 2,
} out_kind;

/* catalogue enum output_source */
typedef enum {
    OUT_SRC_DISARMED = 0,
    OUT_SRC_HOST = 1,
    OUT_SRC_HOLD = 2,
    OUT_SRC_FAILSAFE = 3,
    OUT_SRC_PILOT = 4,
} out_source;

/* One channel, as CONFIG_OUTPUTS carries it (field indices 1..7). */
typedef struct {
    uint8_t kind;
    uint16_t min_us;
    uint16_t max_us;
    uint16_t neutral_us;
    uint16_t failsafe_us;
    uint16_t disarmed_us;
    uint8_t rate_group;
} out_channel_cfg;

/* What out_resolve() decides on. */
typedef struct {
    bool armed;
    bool flight_active; /* arm_flight_active(): pilot may drive motors */
    uint8_t stage;      /* arm_stage */
    bool takeover;      /* pilot switch on and RC signal good */
    const uint16_t *rc; /* RC channels in us (valid when takeover) */
    uint8_t rc_count;
    const uint8_t *passthrough; /* RC channel per output, 0xFF: neutral */
} out_inputs;

/* The timer group a channel belongs to (fixed by the hardware). */
uint8_t out_group_of(uint8_t channel);

/* Defaults (README): channels below CFG_OUT_DEFAULT_MOTORS are motors
 * 1000..2000 us disarmed/failsafe 1000, the others servos 1000..2000 us
 * neutral/failsafe 1500; every group at CFG_PWM_DEFAULT_RATE_HZ. Drives the
 * boot values (motors disarmed, servos neutral) to the timers. */
void out_init(void);

/* CONFIG_OUTPUTS (the caller refuses it while armed). Returns 0, or -1 with
 * *bad_field = the CONFIG_OUTPUTS field index that is out of range. */
int out_config_channel(uint8_t channel, const out_channel_cfg *cfg, uint8_t *bad_field);
/* CONFIG_OUTPUT_RATE. Returns 0, or -1 with *bad_field (0 group, 1 rate). */
int out_config_rate(uint8_t group, uint16_t rate_hz, uint8_t *bad_field);
const out_channel_cfg *out_channel(uint8_t channel);
uint16_t out_rate(uint8_t group);

/* SET_OUTPUTS, already accepted by the dispatcher (open session). Masked
 * values are clamped into range (counted, clamped_mask); motor values while
 * disarmed, values under takeover and values for disabled channels are
 * remembered for the ARM check but counted as rejected. */
void out_command(uint8_t mask, const uint16_t pulse_us[OUT_CHANNELS], bool armed, bool takeover);
/* SET_OUTPUTS without a session: every masked value counted as rejected. */
void out_reject(uint8_t mask);
/* Every motor channel's last host command equals its disarmed value. */
bool out_motors_at_disarmed(void);

/* What each channel should drive now, and who drives it. */
out_source out_resolve(const out_inputs *in, uint16_t pulse_us[OUT_CHANNELS]);
/* Writes the channels whose value changed to the timers (and every channel
 * on the first call after out_init). */
void out_apply(const uint16_t pulse_us[OUT_CHANNELS]);

/* What the timer drives now (compare register read back). */
uint16_t out_read(uint8_t channel);
uint16_t out_clamped_count(void);
uint16_t out_rejected_count(void);
uint8_t out_clamped_mask(void);

#endif /* OUT_H */
