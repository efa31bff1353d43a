#include "arm.h"

#include "core_cfg.h"

static struct {
    bool armed;
    bool flight_active;
    bool clock_running; /* a SET_OUTPUTS or ARM has started the link-loss clock */
    bool have_frame;
    arm_stage stage;
    uint64_t last_set_us;
    uint64_t last_frame_us;
    uint64_t prev_frame_us;
    bool have_prev_frame;
    uint16_t hold_ms;
    uint16_t failsafe_ms;
    uint16_t required;
    uint16_t failsafe_events;
} s;

void arm_init(void)
{
    s.armed = false;
    s.flight_active = false;
    s.clock_running = false;
    s.have_frame = false;
    s.have_prev_frame = false;
    s.stage = ARM_STAGE_NONE;
    s.last_set_us = 0;
    s.last_frame_us = 0;
    s.prev_frame_us = 0;
    s.hold_ms = CFG_HOLD_MS;
    s.failsafe_ms = CFG_FAILSAFE_MS;
    s.required = CFG_ARM_REQUIRED_SENSORS;
    s.failsafe_events = 0;
}

void arm_note_frame(uint64_t now_us)
{
    s.prev_frame_us = s.last_frame_us;
    s.have_prev_frame = s.have_frame;
    s.last_frame_us = now_us;
    s.have_frame = true;
}

unsigned arm_note_set_outputs(uint64_t now_us)
{
    unsigned ev = (s.stage != ARM_STAGE_NONE) ? ARM_EV_RECOVERED : 0u;
    s.stage = ARM_STAGE_NONE;
    s.last_set_us = now_us;
    s.clock_running = true;
    return ev;
}

arm_refuse arm_request(uint64_t now_us, const arm_inputs *in)
{
    if (s.armed)
        return ARM_REFUSE_NONE;
    if (in->takeover)
        return ARM_REFUSE_PILOT_TAKEOVER;
    if (!s.have_prev_frame || now_us - s.prev_frame_us > (uint64_t)s.hold_ms * 1000u)
        return ARM_REFUSE_LINK_UNHEALTHY;
    if (s.stage != ARM_STAGE_NONE)
        return ARM_REFUSE_FAILSAFE_ACTIVE;
    if (in->image_invalid)
        return ARM_REFUSE_IMAGE_INVALID;
    if ((in->sensors_healthy & s.required) != s.required)
        return ARM_REFUSE_SENSOR_UNHEALTHY;
    if (!in->motors_at_disarmed)
        return ARM_REFUSE_MOTORS_NOT_DISARMED_VALUE;
    s.armed = true;
    s.flight_active = true;
    /* Arming starts the link-loss clock: a host that arms and then never
     * streams SET_OUTPUTS reaches FAILSAFE after failsafe_ms. */
    s.last_set_us = now_us;
    s.clock_running = true;
    return ARM_REFUSE_NONE;
}

void arm_disarm(void)
{
    s.armed = false;
    s.flight_active = false;
}

static void enter_failsafe(void)
{
    s.stage = ARM_STAGE_FAILSAFE;
    s.armed = false;
    if (s.failsafe_events < UINT16_MAX)
        s.failsafe_events++;
}

void arm_fault(void)
{
    if (s.stage != ARM_STAGE_FAILSAFE)
        enter_failsafe();
    s.armed = false;
}

unsigned arm_update(uint64_t now_us)
{
    unsigned ev = 0;
    if (!s.clock_running || s.stage == ARM_STAGE_FAILSAFE)
        return 0;
    uint64_t idle = now_us - s.last_set_us;
    if (s.stage == ARM_STAGE_NONE && idle >= (uint64_t)s.hold_ms * 1000u) {
        s.stage = ARM_STAGE_HOLD;
        ev |= ARM_EV_HOLD;
    }
    if (s.stage == ARM_STAGE_HOLD && idle >= (uint64_t)s.failsafe_ms * 1000u) {
        enter_failsafe();
        ev |= ARM_EV_FAILSAFE;
    }
    return ev;
}

uint64_t arm_next_stage_us(void)
{
    if (!s.clock_running || s.stage == ARM_STAGE_FAILSAFE)
        return UINT64_MAX;
    uint64_t ms = s.stage == ARM_STAGE_NONE ? s.hold_ms : s.failsafe_ms;
    return s.last_set_us + ms * 1000u;
}

int arm_config_failsafe(uint16_t hold_ms, uint16_t failsafe_ms, uint8_t *bad_field)
{
    if (hold_ms < CFG_HOLD_MS_MIN || hold_ms >= CFG_FAILSAFE_MS_MAX) {
        *bad_field = 0;
        return -1;
    }
    if (failsafe_ms <= hold_ms || failsafe_ms > CFG_FAILSAFE_MS_MAX) {
        *bad_field = 1;
        return -1;
    }
    s.hold_ms = hold_ms;
    s.failsafe_ms = failsafe_ms;
    return 0;
}

void arm_set_required(uint16_t sensors) { s.required = sensors; }
bool arm_is_armed(void) { return s.armed; }
arm_stage arm_get_stage(void) { return s.stage; }
bool arm_flight_active(void) { return s.flight_active; }
uint16_t arm_failsafe_events(void) { return s.failsafe_events; }
uint16_t arm_hold_ms(void) { return s.hold_ms; }
uint16_t arm_failsafe_ms(void) { return s.failsafe_ms; }
uint16_t arm_required(void) { return s.required; }
