/*
 * PWM outputs: 8 channels in 2 rate groups on hal_pwm_*, with the last line
 * of defence on pulse widths.
 *
 * Group 0 (channels 0-3) and group 1 (channels 4-7) share a timer each, so a
 * group has one frame rate. A group's kind bounds its rate: SERVO 50..333 Hz
 * (digital servos; analog ones want 50), ESC 50..490 Hz (standard PWM ESCs).
 * Every pulse written is clamped into the channel's [min_us, max_us], which
 * itself always lies in PWM_ABS_MIN_US..PWM_ABS_MAX_US, and below the
 * group's period minus PWM_PERIOD_MARGIN_US (a pulse as long as its frame
 * would read as a constant level). Nothing outside 500..2500 us ever reaches
 * hal_pwm_write, whatever the caller asks: the core enforces its own,
 * narrower, limits above this.
 */
#ifndef PWM_H
#define PWM_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#define PWM_ABS_MIN_US 500u
#define PWM_ABS_MAX_US 2500u
#define PWM_PERIOD_MARGIN_US 20u
#define PWM_SERVO_MIN_HZ 50u
#define PWM_SERVO_MAX_HZ 333u
#define PWM_ESC_MIN_HZ 50u
#define PWM_ESC_MAX_HZ 490u
#define PWM_CHANNELS_PER_GROUP (CFG_PWM_CHANNELS / CFG_PWM_GROUPS)

typedef enum {
    PWM_GROUP_SERVO = 0,
    PWM_GROUP_ESC = 1,
} pwm_group_kind;

typedef struct {
    pwm_group_kind group_kind[CFG_PWM_GROUPS]; /* default: group 0 servo, group 1 ESC */
    uint16_t group_rate_hz[CFG_PWM_GROUPS];    /* 0 means 50 */
    uint16_t min_us[CFG_PWM_CHANNELS];         /* 0 means 1000 */
    uint16_t max_us[CFG_PWM_CHANNELS];         /* 0 means 2000 */
    uint16_t initial_us[CFG_PWM_CHANNELS];     /* written at init (clamped); 0 means min_us */
} pwm_cfg;

/* Defaults above: group 0 servo, group 1 ESC, 50 Hz, 1000..2000 us, initial 1000 us. */
pwm_cfg pwm_cfg_default(void);

typedef struct {
    uint32_t writes;
    uint32_t clamped;      /* writes that had to be clamped */
    uint32_t rejected;     /* bad channel/limits/rate arguments */
    uint32_t hal_errors;   /* hal_pwm_set_rate failed */
} pwm_counters;

typedef struct {
    pwm_group_kind kind[CFG_PWM_GROUPS];
    uint16_t rate_hz[CFG_PWM_GROUPS];
    uint16_t min_us[CFG_PWM_CHANNELS];
    uint16_t max_us[CFG_PWM_CHANNELS];
    uint16_t cmd_us[CFG_PWM_CHANNELS]; /* last value written (after clamping) */
    uint8_t clamped_mask;              /* channels whose last write was clamped */
    pwm_counters cnt;
} pwm_dev;

/* Applies the configuration; returns 0 or the first negative hal_err (the
 * offending setting falls back to its default). */
int pwm_init(pwm_dev *d, const pwm_cfg *cfg);
/* Sets a group's rate within its kind's bounds, and only if every channel's
 * max fits in the period. 0 or HAL_ERR_ARG / the HAL's error. */
int pwm_set_rate(pwm_dev *d, uint8_t group, uint16_t rate_hz);
/* Sets a channel's limits: PWM_ABS_MIN_US <= min <= max <= PWM_ABS_MAX_US
 * and max below the group's period. 0 or HAL_ERR_ARG. */
int pwm_set_limits(pwm_dev *d, uint8_t channel, uint16_t min_us, uint16_t max_us);
/* Writes a pulse, clamped; returns the width written (0 for a bad channel). */
uint16_t pwm_write(pwm_dev *d, uint8_t channel, uint16_t pulse_us);
/* Stops a channel's pulses (compare 0: the pin is held low), for disabled
 * outputs; the only value outside 500..2500 us this driver ever writes. */
void pwm_stop(pwm_dev *d, uint8_t channel);
/* The width the timer drives now (hal_pwm_read). */
uint16_t pwm_read(const pwm_dev *d, uint8_t channel);
/* Group of a channel. */
static inline uint8_t pwm_group_of(uint8_t channel) { return (uint8_t)(channel / PWM_CHANNELS_PER_GROUP); }
/* Longest pulse a group's rate allows. */
uint16_t pwm_max_pulse_for_rate(uint16_t rate_hz);

#endif /* PWM_H */
