#include "out.h"

#include "arm.h"
#include "core_cfg.h"
#include "pwm.h"

static struct {
    out_channel_cfg cfg[OUT_CHANNELS];
    uint16_t rate[CFG_PWM_GROUPS];
    uint16_t cmd[OUT_CHANNELS];  /* last host value, clamped */
    uint16_t raw[OUT_CHANNELS];  /* last host value as sent (ARM check) */
    uint8_t have_cmd;            /* channels the host has set since config */
    uint16_t written[OUT_CHANNELS];
    bool written_valid;
    uint16_t clamped;
    uint16_t rejected;
    uint8_t clamped_mask;
    pwm_dev pwm; /* fw-drivers' PWM driver: the last clamp before the timers */
} s;

static void count(uint16_t *c, unsigned n)
{
    uint32_t v = (uint32_t)*c + n;
    *c = (uint16_t)(v > UINT16_MAX ? UINT16_MAX : v);
}

uint8_t out_group_of(uint8_t channel) { return pwm_group_of(channel); }

static uint16_t rest_value(const out_channel_cfg *c)
{
    return c->kind == OUT_KIND_MOTOR ? c->disarmed_us : c->neutral_us;
}

static void reset_command(uint8_t ch)
{
    s.cmd[ch] = rest_value(&s.cfg[ch]);
    s.raw[ch] = s.cmd[ch];
    s.have_cmd &= (uint8_t)~(1u << ch);
    s.clamped_mask &= (uint8_t)~(1u << ch);
}

/* Re-applies the whole configuration to the PWM driver: a group with any
 * servo is a servo group (<= 333 Hz), otherwise an ESC group (<= 490 Hz).
 * Called only while disarmed (configuration is refused while armed); the
 * channels keep the values they were driving. */
static void pwm_rebuild(void)
{
    pwm_cfg pc;
    for (uint8_t g = 0; g < CFG_PWM_GROUPS; g++) {
        pc.group_kind[g] = PWM_GROUP_ESC;
        pc.group_rate_hz[g] = s.rate[g];
    }
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        const out_channel_cfg *c = &s.cfg[ch];
        if (c->kind == OUT_KIND_SERVO)
            pc.group_kind[out_group_of(ch)] = PWM_GROUP_SERVO;
        pc.min_us[ch] = c->min_us;
        pc.max_us[ch] = c->max_us;
        pc.initial_us[ch] = s.written_valid && s.written[ch] ? s.written[ch] : rest_value(c);
    }
    (void)pwm_init(&s.pwm, &pc);
    s.written_valid = false; /* pwm_init wrote every channel: write ours again */
}

void out_init(void)
{
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        out_channel_cfg *c = &s.cfg[ch];
        bool motor = ch < CFG_OUT_DEFAULT_MOTORS;
        c->kind = motor ? OUT_KIND_MOTOR : OUT_KIND_SERVO;
        c->min_us = 1000;
        c->max_us = 2000;
        c->neutral_us = motor ? 1000 : 1500;
        c->failsafe_us = c->neutral_us;
        c->disarmed_us = c->neutral_us;
        c->rate_group = out_group_of(ch);
    }
    s.have_cmd = 0;
    s.clamped = 0;
    s.rejected = 0;
    s.clamped_mask = 0;
    s.written_valid = false;
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++)
        reset_command(ch);
    for (uint8_t g = 0; g < CFG_PWM_GROUPS; g++)
        s.rate[g] = CFG_PWM_DEFAULT_RATE_HZ;
    pwm_rebuild();
}

static bool in_pwm_range(uint16_t v)
{
    return v >= CFG_PWM_MIN_US && v <= CFG_PWM_MAX_US;
}

/* A pulse must end before the next frame starts (with the PWM driver's
 * margin). */
static bool fits_period(uint16_t max_us, uint16_t rate_hz)
{
    return max_us <= pwm_max_pulse_for_rate(rate_hz);
}

int out_config_channel(uint8_t channel, const out_channel_cfg *c, uint8_t *bad_field)
{
    if (channel >= OUT_CHANNELS) {
        *bad_field = 0;
        return -1;
    }
    uint8_t g = out_group_of(channel);
    if (c->kind > OUT_KIND_DISABLED ||
        (c->kind == OUT_KIND_SERVO && s.rate[g] > CFG_PWM_SERVO_RATE_MAX_HZ)) {
        *bad_field = 1;
        return -1;
    }
    if (!in_pwm_range(c->min_us)) {
        *bad_field = 2;
        return -1;
    }
    if (!in_pwm_range(c->max_us) || c->max_us < c->min_us || !fits_period(c->max_us, s.rate[g])) {
        *bad_field = 3;
        return -1;
    }
    const uint16_t vals[3] = {c->neutral_us, c->failsafe_us, c->disarmed_us};
    for (uint8_t i = 0; i < 3; i++) {
        if (vals[i] < c->min_us || vals[i] > c->max_us) {
            *bad_field = (uint8_t)(4 + i);
            return -1;
        }
    }
    if (c->rate_group != g) {
        *bad_field = 7;
        return -1;
    }
    s.cfg[channel] = *c;
    reset_command(channel);
    if (s.written_valid)
        s.written[channel] = rest_value(c);
    pwm_rebuild();
    return 0;
}

int out_config_rate(uint8_t group, uint16_t rate_hz, uint8_t *bad_field)
{
    if (group >= CFG_PWM_GROUPS) {
        *bad_field = 0;
        return -1;
    }
    uint16_t max_hz = CFG_PWM_MOTOR_RATE_MAX_HZ;
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        const out_channel_cfg *c = &s.cfg[ch];
        if (out_group_of(ch) != group || c->kind == OUT_KIND_DISABLED)
            continue;
        if (c->kind == OUT_KIND_SERVO && max_hz > CFG_PWM_SERVO_RATE_MAX_HZ)
            max_hz = CFG_PWM_SERVO_RATE_MAX_HZ;
        if (!fits_period(c->max_us, rate_hz))
            max_hz = 0;
    }
    if (rate_hz < CFG_PWM_RATE_MIN_HZ || rate_hz > max_hz) {
        *bad_field = 1;
        return -1;
    }
    uint16_t old = s.rate[group];
    s.rate[group] = rate_hz;
    pwm_rebuild();
    if (s.pwm.rate_hz[group] != rate_hz) { /* the timer refused it */
        s.rate[group] = old;
        pwm_rebuild();
        *bad_field = 1;
        return -1;
    }
    return 0;
}

const out_channel_cfg *out_channel(uint8_t channel) { return &s.cfg[channel]; }
uint16_t out_rate(uint8_t group) { return s.rate[group]; }

void out_command(uint8_t mask, const uint16_t pulse_us[OUT_CHANNELS], bool armed, bool takeover)
{
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        if (!(mask & (1u << ch)))
            continue;
        const out_channel_cfg *c = &s.cfg[ch];
        uint16_t v = pulse_us[ch];
        s.raw[ch] = v;
        if (c->kind == OUT_KIND_DISABLED) {
            count(&s.rejected, 1);
            continue;
        }
        uint16_t cl = v < c->min_us ? c->min_us : (v > c->max_us ? c->max_us : v);
        if (cl != v) {
            count(&s.clamped, 1);
            s.clamped_mask |= (uint8_t)(1u << ch);
        } else {
            s.clamped_mask &= (uint8_t)~(1u << ch);
        }
        s.cmd[ch] = cl;
        s.have_cmd |= (uint8_t)(1u << ch);
        if (takeover || (c->kind == OUT_KIND_MOTOR && !armed))
            count(&s.rejected, 1);
    }
}

void out_reject(uint8_t mask)
{
    unsigned n = 0;
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++)
        n += (mask >> ch) & 1u;
    count(&s.rejected, n);
}

bool out_motors_at_disarmed(void)
{
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        if (s.cfg[ch].kind == OUT_KIND_MOTOR && s.raw[ch] != s.cfg[ch].disarmed_us)
            return false;
    }
    return true;
}

static uint16_t clamp_to(const out_channel_cfg *c, uint16_t v)
{
    return v < c->min_us ? c->min_us : (v > c->max_us ? c->max_us : v);
}

static uint16_t pilot_value(const out_inputs *in, uint8_t ch)
{
    const out_channel_cfg *c = &s.cfg[ch];
    if (c->kind == OUT_KIND_MOTOR && !in->flight_active)
        return c->disarmed_us;
    uint8_t src = in->passthrough[ch];
    if (src == 0xFF || src >= in->rc_count)
        return rest_value(c);
    return clamp_to(c, in->rc[src]);
}

out_source out_resolve(const out_inputs *in, uint16_t pulse_us[OUT_CHANNELS])
{
    out_source src;
    if (in->takeover)
        src = OUT_SRC_PILOT;
    else if (in->stage == ARM_STAGE_FAILSAFE)
        src = OUT_SRC_FAILSAFE;
    else if (in->stage == ARM_STAGE_HOLD)
        src = OUT_SRC_HOLD;
    else if (in->armed || s.have_cmd)
        src = OUT_SRC_HOST;
    else
        src = OUT_SRC_DISARMED;

    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        const out_channel_cfg *c = &s.cfg[ch];
        uint16_t v;
        if (c->kind == OUT_KIND_DISABLED)
            v = 0;
        else if (src == OUT_SRC_PILOT)
            v = pilot_value(in, ch);
        else if (src == OUT_SRC_FAILSAFE)
            v = c->failsafe_us;
        else if (c->kind == OUT_KIND_MOTOR && !in->armed)
            v = c->disarmed_us;
        else
            v = s.cmd[ch]; /* HOST and HOLD: the last host value (or rest) */
        pulse_us[ch] = v;
    }
    return src;
}

void out_apply(const uint16_t pulse_us[OUT_CHANNELS])
{
    for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++) {
        if (!s.written_valid || s.written[ch] != pulse_us[ch]) {
            if (pulse_us[ch] == 0)
                pwm_stop(&s.pwm, ch); /* disabled channel: held low, no pulses */
            else
                (void)pwm_write(&s.pwm, ch, pulse_us[ch]);
            s.written[ch] = pulse_us[ch];
        }
    }
    s.written_valid = true;
}

uint16_t out_read(uint8_t channel) { return hal_pwm_read(channel); }

uint16_t out_clamped_count(void) { return s.clamped; }
uint16_t out_rejected_count(void) { return s.rejected; }
uint8_t out_clamped_mask(void) { return s.clamped_mask; }
