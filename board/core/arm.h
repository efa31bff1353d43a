/*
 * Arming and the staged link-loss failsafe (protocol/SPEC.md section 4).
 *
 * Pure state machine: every function takes the board time it acts at, so
 * the unit tests drive it to the microsecond. No HAL calls.
 *
 *   DISARMED --ARM accepted--> ARMED --DISARM / FAILSAFE stage--> DISARMED
 *
 * Link stages, on the time since the last accepted SET_OUTPUTS (the clock
 * starts at the first one, and again at every ARM):
 *   NONE --hold_ms--> HOLD --failsafe_ms--> FAILSAFE (disarm, count event)
 *   any stage --SET_OUTPUTS--> NONE (motors stay disarmed until a new ARM)
 */
#ifndef ARM_H
#define ARM_H

#include <stdbool.h>
#include <stdint.h>

/* catalogue enum failsafe_state */
typedef enum {
    ARM_STAGE_NONE = 0,
    ARM_STAGE_HOLD = 1,
    ARM_STAGE_FAILSAFE = 2,
} arm_stage;

/* catalogue enum refuse_reason */
typedef enum {
    ARM_REFUSE_NONE = 0,
    ARM_REFUSE_ARMED = 1,
    ARM_REFUSE_LINK_UNHEALTHY = 2,
    ARM_REFUSE_MOTORS_NOT_DISARMED_VALUE = 3,
    ARM_REFUSE_SENSOR_UNHEALTHY = 4,
    ARM_REFUSE_PILOT_TAKEOVER = 5,
    ARM_REFUSE_FAILSAFE_ACTIVE = 6,
    ARM_REFUSE_IMAGE_INVALID = 7,
} arm_refuse;

/* Events returned by arm_update() (bit mask). */
#define ARM_EV_HOLD 0x01u      /* entered HOLD */
#define ARM_EV_FAILSAFE 0x02u  /* entered FAILSAFE (and disarmed if armed) */
#define ARM_EV_RECOVERED 0x04u /* SET_OUTPUTS after HOLD or FAILSAFE */

/* What ARM is judged on, besides the link timing. The dispatcher has
 * already checked the magic and the open session. */
typedef struct {
    bool takeover;           /* the safety pilot holds the outputs */
    bool motors_at_disarmed; /* every motor channel commanded at its disarmed value */
    uint16_t sensors_healthy; /* sensor_bit mask */
    bool image_invalid;      /* image self-check failed (UNCHECKED is not invalid) */
} arm_inputs;

void arm_init(void);

/* A valid frame (CRC and decode OK) arrived from the host at now_us. */
void arm_note_frame(uint64_t now_us);
/* An accepted SET_OUTPUTS arrived: restarts the link-loss clock. Returns
 * ARM_EV_RECOVERED if it ended a HOLD or FAILSAFE stage, else 0. */
unsigned arm_note_set_outputs(uint64_t now_us);

/* ARM command (after its magic was checked). The link is live when the
 * valid frame before this one arrived within hold_ms. Returns
 * ARM_REFUSE_NONE when armed (also when already armed), else the reason. */
arm_refuse arm_request(uint64_t now_us, const arm_inputs *in);

/* DISARM command: always accepted. Ends a flight (see arm_flight_active). */
void arm_disarm(void);

/* A sensor fault while armed: jump to FAILSAFE now (disarm, count). */
void arm_fault(void);

/* Advances the stages to now_us; returns the ARM_EV_* that happened. */
unsigned arm_update(uint64_t now_us);
/* When arm_update would next change the stage (hold, then failsafe) if no
 * SET_OUTPUTS arrives; UINT64_MAX when the link-loss clock is not running. */
uint64_t arm_next_stage_us(void);

/* CONFIG_FAILSAFE: CFG_HOLD_MS_MIN <= hold_ms < failsafe_ms <=
 * CFG_FAILSAFE_MS_MAX. Returns 0, or -1 with *bad_field set (0 hold_ms,
 * 1 failsafe_ms). */
int arm_config_failsafe(uint16_t hold_ms, uint16_t failsafe_ms, uint8_t *bad_field);
void arm_set_required(uint16_t sensors);

bool arm_is_armed(void);
arm_stage arm_get_stage(void);
/* True from an accepted ARM until DISARM (a link-loss disarm keeps it, so a
 * safety pilot who takes over after link loss still drives the motors). */
bool arm_flight_active(void);
uint16_t arm_failsafe_events(void);
uint16_t arm_hold_ms(void);
uint16_t arm_failsafe_ms(void);
uint16_t arm_required(void);

#endif /* ARM_H */
