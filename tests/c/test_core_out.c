/* Output channels on the real PWM driver and the host port's timers:
 * defaults, CONFIG_OUTPUTS / CONFIG_OUTPUT_RATE validation field by field,
 * clamping and rejection counters, and what each source drives. */
#include <stdint.h>

#include "arm.h"
#include "host_port.h"
#include "out.h"
#include "test_core_util.h"

static uint16_t pulses[OUT_CHANNELS];

static out_inputs inputs(bool armed, uint8_t stage)
{
    static const uint8_t identity[8] = {0, 1, 2, 3, 4, 5, 6, 7};
    out_inputs in = {.armed = armed, .flight_active = armed, .stage = stage, .takeover = false,
                     .rc = NULL, .rc_count = 0, .passthrough = identity};
    return in;
}

static out_source drive(const out_inputs *in)
{
    out_source s = out_resolve(in, pulses);
    out_apply(pulses);
    return s;
}

static void fresh(void)
{
    hp_power_on();
    out_init();
}

static void test_defaults(void)
{
    fresh();
    out_inputs in = inputs(false, ARM_STAGE_NONE);
    CHECK_EQ(drive(&in), OUT_SRC_DISARMED);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(1), 1000);
    for (uint8_t ch = 2; ch < 8; ch++)
        CHECK_EQ(hp_pwm_pulse(ch), 1500);
    CHECK_EQ(hp_pwm_rate(0), 50);
    CHECK_EQ(hp_pwm_rate(1), 50);
    CHECK_EQ(out_channel(0)->kind, OUT_KIND_MOTOR);
    CHECK_EQ(out_channel(2)->kind, OUT_KIND_SERVO);
    CHECK(out_motors_at_disarmed());
    /* only changed channels are written again */
    uint32_t w = hp_pwm_writes(3);
    drive(&in);
    CHECK_EQ(hp_pwm_writes(3), w);
}

static void expect_bad(uint8_t ch, out_channel_cfg c, uint8_t field)
{
    uint8_t bad = 0xEE;
    CHECK_EQ(out_config_channel(ch, &c, &bad), -1);
    CHECK_EQ(bad, field);
}

static void test_config_validation(void)
{
    fresh();
    const out_channel_cfg ok = {.kind = OUT_KIND_SERVO, .min_us = 1100, .max_us = 1900,
                                .neutral_us = 1500, .failsafe_us = 1400, .disarmed_us = 1500,
                                .rate_group = 0};
    out_channel_cfg c = ok;
    expect_bad(8, c, 0);
    c = ok; c.kind = 3; expect_bad(2, c, 1);
    c = ok; c.min_us = 499; expect_bad(2, c, 2);
    c = ok; c.min_us = 2501; expect_bad(2, c, 2);
    c = ok; c.max_us = 2501; expect_bad(2, c, 3);
    c = ok; c.max_us = 1099; expect_bad(2, c, 3);
    c = ok; c.neutral_us = 1901; expect_bad(2, c, 4);
    c = ok; c.failsafe_us = 1099; expect_bad(2, c, 5);
    c = ok; c.disarmed_us = 2000; expect_bad(2, c, 6);
    c = ok; c.rate_group = 1; expect_bad(2, c, 7);
    c = ok; expect_bad(5, c, 7); /* channel 5 is in group 1 */
    /* nothing changed by the refusals */
    CHECK_EQ(out_channel(2)->min_us, 1000);
    uint8_t bad = 0xEE;
    c = ok;
    CHECK_EQ(out_config_channel(2, &c, &bad), 0);
    CHECK_EQ(out_channel(2)->min_us, 1100);
    CHECK_EQ(out_channel(2)->failsafe_us, 1400);
    /* the PWM driver got the limits too: a pulse beyond them is clamped there */
    out_inputs in = inputs(false, ARM_STAGE_NONE);
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
}

static void test_rates(void)
{
    uint8_t bad = 0xEE;
    fresh();
    CHECK_EQ(out_config_rate(2, 100, &bad), -1);
    CHECK_EQ(bad, 0);
    CHECK_EQ(out_config_rate(0, 49, &bad), -1);
    CHECK_EQ(bad, 1);
    /* group 0 has servos: 333 Hz at most */
    CHECK_EQ(out_config_rate(0, 334, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(out_config_rate(0, 333, &bad), 0);
    CHECK_EQ(hp_pwm_rate(0), 333);
    /* group 1 all motors: up to 490 Hz */
    const out_channel_cfg esc = {.kind = OUT_KIND_MOTOR, .min_us = 1000, .max_us = 2000,
                                 .neutral_us = 1000, .failsafe_us = 1000, .disarmed_us = 1000,
                                 .rate_group = 1};
    for (uint8_t ch = 4; ch < 8; ch++)
        CHECK_EQ(out_config_channel(ch, &esc, &bad), 0);
    CHECK_EQ(out_config_rate(1, 491, &bad), -1);
    CHECK_EQ(out_config_rate(1, 490, &bad), 0);
    CHECK_EQ(hp_pwm_rate(1), 490);
    /* at 490 Hz (2040 us frames) a 2100 us maximum does not fit */
    out_channel_cfg longer = esc;
    longer.max_us = 2100;
    CHECK_EQ(out_config_channel(4, &longer, &bad), -1);
    CHECK_EQ(bad, 3);
    /* and a servo cannot join a 490 Hz group */
    out_channel_cfg servo = esc;
    servo.kind = OUT_KIND_SERVO;
    servo.neutral_us = servo.failsafe_us = servo.disarmed_us = 1500;
    CHECK_EQ(out_config_channel(4, &servo, &bad), -1);
    CHECK_EQ(bad, 1);
    /* 400 Hz (2500 us frames) with a 2500 us max does not fit either */
    fresh();
    out_channel_cfg wide = esc;
    wide.rate_group = 0;
    wide.max_us = 2500;
    for (uint8_t ch = 0; ch < 4; ch++)
        CHECK_EQ(out_config_channel(ch, &wide, &bad), 0);
    CHECK_EQ(out_config_rate(0, 400, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(out_config_rate(0, 300, &bad), 0);
}

static void test_clamp_and_reject(void)
{
    fresh();
    uint16_t cmd[8] = {1800, 1000, 2600, 400, 1500, 1700, 0, 65535};
    /* disarmed: motors 0-1 rejected (2), servos 2..7 accepted; 2,3,6,7 clamped */
    out_command(0xFF, cmd, false, false);
    CHECK_EQ(out_rejected_count(), 2);
    CHECK_EQ(out_clamped_count(), 4);
    CHECK_EQ(out_clamped_mask(), 0xCC);
    CHECK(!out_motors_at_disarmed()); /* motor 0 was commanded 1800 */
    out_inputs in = inputs(false, ARM_STAGE_NONE);
    CHECK_EQ(drive(&in), OUT_SRC_HOST);
    CHECK_EQ(hp_pwm_pulse(0), 1000); /* disarmed value, not 1800 */
    CHECK_EQ(hp_pwm_pulse(2), 2000);
    CHECK_EQ(hp_pwm_pulse(3), 1000);
    CHECK_EQ(hp_pwm_pulse(5), 1700);
    CHECK_EQ(hp_pwm_pulse(6), 1000);
    CHECK_EQ(hp_pwm_pulse(7), 2000);
    /* an in-range value clears the channel's clamped bit */
    uint16_t two[8] = {1000, 1000, 1600, 0, 0, 0, 0, 0};
    out_command(0x07, two, false, false);
    CHECK_EQ(out_clamped_mask(), 0xC8);
    CHECK(out_motors_at_disarmed());
    CHECK_EQ(out_rejected_count(), 4);
    /* unmasked channels keep their value */
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(2), 1600);
    CHECK_EQ(hp_pwm_pulse(5), 1700);
    /* no session: every masked value rejected */
    out_reject(0x0F);
    CHECK_EQ(out_rejected_count(), 8);
    /* a disabled channel: held low, commands rejected */
    uint8_t bad;
    out_channel_cfg off = *out_channel(6);
    off.kind = OUT_KIND_DISABLED;
    CHECK_EQ(out_config_channel(6, &off, &bad), 0);
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(6), 0);
    out_command(0x40, cmd, true, false);
    CHECK_EQ(out_rejected_count(), 9);
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(6), 0);
}

static void test_sources(void)
{
    fresh();
    uint16_t cmd[8] = {1300, 1350, 1600, 1400, 1500, 1500, 1500, 1500};
    out_command(0xFF, cmd, true, false);
    CHECK_EQ(out_rejected_count(), 0);
    out_inputs in = inputs(true, ARM_STAGE_NONE);
    CHECK_EQ(drive(&in), OUT_SRC_HOST);
    CHECK_EQ(hp_pwm_pulse(0), 1300);
    CHECK_EQ(hp_pwm_pulse(1), 1350);
    in.stage = ARM_STAGE_HOLD;
    CHECK_EQ(drive(&in), OUT_SRC_HOLD);
    CHECK_EQ(hp_pwm_pulse(0), 1300);
    CHECK_EQ(hp_pwm_pulse(2), 1600);
    in = inputs(false, ARM_STAGE_FAILSAFE);
    CHECK_EQ(drive(&in), OUT_SRC_FAILSAFE);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
    /* back to host while disarmed: servo follows, motor at disarmed value */
    in = inputs(false, ARM_STAGE_NONE);
    CHECK_EQ(drive(&in), OUT_SRC_HOST);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1600);
}

static void test_takeover(void)
{
    fresh();
    uint16_t rc[16];
    for (int i = 0; i < 16; i++)
        rc[i] = (uint16_t)(1100 + 50 * i);
    rc[3] = 2400; /* beyond channel 2's max: clamped */
    const uint8_t pass[8] = {2, 0, 3, 0xFF, 15, 1, 1, 1};
    out_inputs in = inputs(true, ARM_STAGE_NONE);
    in.takeover = true;
    in.rc = rc;
    in.rc_count = 16;
    in.passthrough = pass;
    uint16_t cmd[8] = {1900, 1900, 1900, 1900, 1900, 1900, 1900, 1900};
    out_command(0xFF, cmd, true, true);
    CHECK_EQ(out_rejected_count(), 8);
    CHECK_EQ(drive(&in), OUT_SRC_PILOT);
    CHECK_EQ(hp_pwm_pulse(0), 1200); /* rc[2] */
    CHECK_EQ(hp_pwm_pulse(1), 1100); /* rc[0] */
    CHECK_EQ(hp_pwm_pulse(2), 2000); /* rc[3] clamped */
    CHECK_EQ(hp_pwm_pulse(3), 1500); /* 0xFF: neutral */
    CHECK_EQ(hp_pwm_pulse(4), 1850); /* rc[15] */
    /* an RC channel the receiver does not send: neutral */
    in.rc_count = 8;
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(4), 1500);
    /* no flight since boot: the pilot's throttle does not reach the motors */
    in.flight_active = false;
    in.armed = false;
    drive(&in);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 2000);
    /* takeover ends: the host's last values return (armed) */
    in = inputs(true, ARM_STAGE_NONE);
    CHECK_EQ(drive(&in), OUT_SRC_HOST);
    CHECK_EQ(hp_pwm_pulse(0), 1900);
}

int main(void)
{
    RUN(test_defaults);
    RUN(test_config_validation);
    RUN(test_rates);
    RUN(test_clamp_and_reject);
    RUN(test_sources);
    RUN(test_takeover);
    return core_report("test_core_out");
}
