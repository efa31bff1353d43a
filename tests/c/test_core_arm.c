/* The pure state machines of the core, driven with their own inputs:
 * arming rules, the link-loss timeline to the microsecond, the telemetry
 * scheduler and the image self-check. */
#include <stdint.h>
#include <stdlib.h>

#include "arm.h"
#include "core_cfg.h"
#include "img.h"
#include "proto_frame.h"
#include "test_core_util.h"
#include "tlm.h"

static const arm_inputs good = {
    .takeover = false, .motors_at_disarmed = true, .sensors_healthy = 0x0001, .image_invalid = false};

/* A host that has spoken (HELLO_REQ at t) and then asks to ARM at t + dt. */
static arm_refuse arm_after(uint64_t t, uint64_t dt, const arm_inputs *in)
{
    arm_note_frame(t);
    arm_note_frame(t + dt); /* the ARM frame itself */
    return arm_request(t + dt, in);
}

static void test_boot_disarmed(void)
{
    arm_init();
    CHECK(!arm_is_armed());
    CHECK_EQ(arm_get_stage(), ARM_STAGE_NONE);
    CHECK_EQ(arm_hold_ms(), 100);
    CHECK_EQ(arm_failsafe_ms(), 300);
    CHECK_EQ(arm_required(), 0x0001);
    /* no host ever: no stage ever */
    CHECK_EQ(arm_update(10000000), 0);
    CHECK_EQ(arm_get_stage(), ARM_STAGE_NONE);
}

static void test_arm_rules(void)
{
    arm_inputs in = good;
    arm_init();
    /* only the ARM frame, nothing before: link not live */
    arm_note_frame(5000);
    CHECK_EQ(arm_request(5000, &in), ARM_REFUSE_LINK_UNHEALTHY);
    /* previous frame exactly hold_ms before: live; one us more: not */
    arm_init();
    CHECK_EQ(arm_after(1000, 100001, &in), ARM_REFUSE_LINK_UNHEALTHY);
    arm_init();
    CHECK_EQ(arm_after(1000, 100000, &in), ARM_REFUSE_NONE);
    CHECK(arm_is_armed());
    CHECK(arm_flight_active());
    /* already armed: accepted again, nothing changes */
    CHECK_EQ(arm_request(101000, &in), ARM_REFUSE_NONE);

    arm_init();
    in = good;
    in.takeover = true;
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_PILOT_TAKEOVER);
    arm_init();
    in = good;
    in.motors_at_disarmed = false;
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_MOTORS_NOT_DISARMED_VALUE);
    arm_init();
    in = good;
    in.sensors_healthy = 0x00FE; /* everything but the IMU */
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_SENSOR_UNHEALTHY);
    arm_init();
    in = good;
    in.image_invalid = true;
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_IMAGE_INVALID);
    CHECK(!arm_is_armed());

    /* CONFIG_ARMING: no sensor required -> an IMU-less stand can arm */
    arm_init();
    arm_set_required(0);
    in = good;
    in.sensors_healthy = 0;
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_NONE);
    /* GPS and IMU required, only IMU healthy */
    arm_init();
    arm_set_required(0x0003);
    in = good;
    CHECK_EQ(arm_after(0, 10, &in), ARM_REFUSE_SENSOR_UNHEALTHY);
}

static void test_failsafe_timeline(void)
{
    const uint64_t t0 = 1234567;
    arm_init();
    CHECK_EQ(arm_after(t0 - 1000, 1000, &good), ARM_REFUSE_NONE);
    CHECK_EQ(arm_note_set_outputs(t0), 0);
    /* hold starts exactly at t0 + 100 ms */
    CHECK_EQ(arm_update(t0 + 99999), 0);
    CHECK_EQ(arm_get_stage(), ARM_STAGE_NONE);
    CHECK_EQ(arm_update(t0 + 100000), ARM_EV_HOLD);
    CHECK_EQ(arm_get_stage(), ARM_STAGE_HOLD);
    CHECK(arm_is_armed());
    /* failsafe exactly at t0 + 300 ms */
    CHECK_EQ(arm_update(t0 + 299999), 0);
    CHECK(arm_is_armed());
    CHECK_EQ(arm_update(t0 + 300000), ARM_EV_FAILSAFE);
    CHECK_EQ(arm_get_stage(), ARM_STAGE_FAILSAFE);
    CHECK(!arm_is_armed());
    CHECK(arm_flight_active()); /* a pilot may still take over the motors */
    CHECK_EQ(arm_failsafe_events(), 1);
    /* stays there, counted once */
    CHECK_EQ(arm_update(t0 + 900000), 0);
    CHECK_EQ(arm_failsafe_events(), 1);
    /* the link comes back: stage ends, motors stay disarmed */
    CHECK_EQ(arm_note_set_outputs(t0 + 1000000), ARM_EV_RECOVERED);
    CHECK_EQ(arm_get_stage(), ARM_STAGE_NONE);
    CHECK(!arm_is_armed());
    /* re-arming needs a new ARM */
    arm_note_frame(t0 + 1000000);
    arm_note_frame(t0 + 1000500);
    CHECK_EQ(arm_request(t0 + 1000500, &good), ARM_REFUSE_NONE);
    CHECK(arm_is_armed());
    /* DISARM ends the flight */
    arm_disarm();
    CHECK(!arm_is_armed());
    CHECK(!arm_flight_active());
}

static void test_failsafe_without_stream(void)
{
    /* armed but the host never streams SET_OUTPUTS: ARM starts the clock */
    arm_init();
    CHECK_EQ(arm_after(0, 50000, &good), ARM_REFUSE_NONE);
    CHECK_EQ(arm_update(50000 + 100000), ARM_EV_HOLD);
    CHECK_EQ(arm_update(50000 + 300000), ARM_EV_FAILSAFE);
    CHECK(!arm_is_armed());
    /* HOLD and FAILSAFE stages refuse ARM until SET_OUTPUTS resumes */
    arm_note_frame(400000);
    arm_note_frame(400010);
    CHECK_EQ(arm_request(400010, &good), ARM_REFUSE_FAILSAFE_ACTIVE);
}

static void test_failsafe_big_jump(void)
{
    /* a single update far past both deadlines goes straight to FAILSAFE */
    arm_init();
    CHECK_EQ(arm_after(0, 10, &good), ARM_REFUSE_NONE);
    (void)arm_note_set_outputs(20);
    CHECK_EQ(arm_update(20 + 5000000), ARM_EV_HOLD | ARM_EV_FAILSAFE);
    CHECK(!arm_is_armed());
}

static void test_config_failsafe(void)
{
    uint8_t bad = 0xEE;
    arm_init();
    CHECK_EQ(arm_config_failsafe(9, 300, &bad), -1);
    CHECK_EQ(bad, 0);
    CHECK_EQ(arm_config_failsafe(200, 200, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(arm_config_failsafe(200, 10001, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(arm_hold_ms(), 100);
    CHECK_EQ(arm_config_failsafe(50, 120, &bad), 0);
    CHECK_EQ(arm_hold_ms(), 50);
    CHECK_EQ(arm_failsafe_ms(), 120);
    CHECK_EQ(arm_after(0, 10, &good), ARM_REFUSE_NONE);
    (void)arm_note_set_outputs(1000);
    CHECK_EQ(arm_update(1000 + 49999), 0);
    CHECK_EQ(arm_update(1000 + 50000), ARM_EV_HOLD);
    CHECK_EQ(arm_update(1000 + 119999), 0);
    CHECK_EQ(arm_update(1000 + 120000), ARM_EV_FAILSAFE);
}

static void test_fault(void)
{
    arm_init();
    CHECK_EQ(arm_after(0, 10, &good), ARM_REFUSE_NONE);
    arm_fault();
    CHECK(!arm_is_armed());
    CHECK_EQ(arm_get_stage(), ARM_STAGE_FAILSAFE);
    CHECK_EQ(arm_failsafe_events(), 1);
}

/* ---- telemetry scheduler ---- */

static void test_tlm_defaults_and_config(void)
{
    uint8_t bad = 0xEE;
    tlm_init();
    CHECK_EQ(tlm_rate(0x10), 10);
    CHECK_EQ(tlm_rate(0x11), 1000);
    CHECK_EQ(tlm_rate(0x13), 10);
    CHECK_EQ(tlm_rate(0x14), 20);
    CHECK_EQ(tlm_rate(0x15), 50);
    CHECK_EQ(tlm_rate(0x16), 80);
    CHECK_EQ(tlm_rate(0x17), 10);
    CHECK_EQ(tlm_rate(0x18), 50);
    CHECK_EQ(tlm_rate(0x19), 50);
    CHECK_EQ(tlm_set_rate(0x20, 10, &bad), -1);
    CHECK_EQ(bad, 0);
    CHECK_EQ(tlm_set_rate(0x0F, 10, &bad), -1);
    CHECK_EQ(bad, 0);
    CHECK_EQ(tlm_set_rate(0x10, 1001, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(tlm_set_rate(0x12, 4001, &bad), -1);
    CHECK_EQ(bad, 1);
    CHECK_EQ(tlm_set_rate(0x10, 0, &bad), 0);
    CHECK(!tlm_due(0x10, 0));
    CHECK(!tlm_due(0x10, 10000000));
    /* IMU rate follows the ODR until set explicitly */
    tlm_set_imu_odr(200);
    CHECK_EQ(tlm_rate(0x11), 200);
    tlm_set_imu_odr(8000);
    CHECK_EQ(tlm_rate(0x11), 1000);
    CHECK_EQ(tlm_set_rate(0x11, 250, &bad), 0);
    tlm_set_imu_odr(500);
    CHECK_EQ(tlm_rate(0x11), 250);
}

static void test_tlm_periodic(void)
{
    tlm_init();
    unsigned sent = 0;
    /* 10 s at a 1 ms loop with 37 us of jitter: exactly 10 Hz */
    for (uint64_t t = 0; t < 10000000; t += 1000)
        sent += tlm_due(0x10, t + (t / 1000 % 3) * 37);
    CHECK_EQ(sent, 100);
    /* a loop stall of 2 s does not produce a catch-up burst */
    tlm_init();
    CHECK(tlm_due(0x10, 0));
    CHECK(tlm_due(0x10, 100000));
    CHECK(tlm_due(0x10, 2100000));
    CHECK(!tlm_due(0x10, 2101000));
    CHECK(!tlm_due(0x10, 2199000));
    CHECK(tlm_due(0x10, 2200000));
}

static void test_tlm_samples(void)
{
    uint8_t bad;
    tlm_init();
    /* 1 kHz samples with +-20 us jitter at rate 1000: every one passes */
    unsigned sent = 0;
    srand(7);
    for (unsigned k = 0; k < 5000; k++)
        sent += tlm_take(0x11, (uint64_t)k * 1000u + (unsigned)(rand() % 41) - 20u + 100u);
    CHECK_EQ(sent, 5000);
    /* decimated to 200 Hz: 1 in 5 */
    CHECK_EQ(tlm_set_rate(0x11, 200, &bad), 0);
    sent = 0;
    for (unsigned k = 0; k < 5000; k++)
        sent += tlm_take(0x11, (uint64_t)k * 1000u);
    CHECK_EQ(sent, 1000);
    /* 80 Hz load cells (12.5 ms) sent at 80 Hz: all */
    sent = 0;
    for (unsigned k = 0; k < 800; k++)
        sent += tlm_take(0x16, (uint64_t)k * 12500u);
    CHECK_EQ(sent, 800);
    /* ... and at 20 Hz: one in four */
    CHECK_EQ(tlm_set_rate(0x16, 20, &bad), 0);
    sent = 0;
    for (unsigned k = 0; k < 800; k++)
        sent += tlm_take(0x16, (uint64_t)k * 12500u);
    CHECK_EQ(sent, 200);
}

/* ---- image self-check ---- */

static uint8_t flash[8192];

/* Bitwise CRC-32/ISO-HDLC (what zlib.crc32 computes), independent of the
 * table-driven proto_crc32 the firmware uses. */
static uint32_t ref_crc32(const uint8_t *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++)
            c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static void make_image(uint32_t len)
{
    for (unsigned i = 0; i < sizeof flash; i++)
        flash[i] = (uint8_t)(i * 7u + 3u);
    uint8_t *h = flash + 0x200;
    memset(h, 0, 32);
    put32(h, 0x4D494C52u);
    h[4] = 1;
    h[6] = 0x05;
    h[7] = 0x04;
    h[8] = 2;
    h[9] = 7;
    h[10] = 9;
    put32(h + 12, len);
    put32(h + 20, 0xCAFEF00Du);
    put32(h + 24, 0x08000000u);
    /* the CRC as the stamper computes it: zlib over the image, field as 0 */
    uint32_t crc = ref_crc32(flash, len < sizeof flash ? len : sizeof flash);
    put32(h + 16, crc);
}

static void test_image(void)
{
    img_info o;
    make_image(4000);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_VALID);
    CHECK_EQ(o.fw_major, 2);
    CHECK_EQ(o.fw_minor, 7);
    CHECK_EQ(o.fw_patch, 9);
    CHECK_EQ(o.build_id, 0xCAFEF00Du);
    CHECK_EQ(o.crc_computed, o.crc_stored);

    /* a flipped bit inside the covered length */
    flash[3999] ^= 0x10;
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_INVALID);
    CHECK_EQ(o.verdict, IMG_BAD_CRC);
    CHECK_EQ(o.fw_major, CFG_FW_VERSION_MAJOR);
    CHECK_EQ(o.build_id, CFG_BUILD_ID);
    /* ... but one beyond it does not matter */
    make_image(4000);
    flash[4000] ^= 0x10;
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_VALID);

    make_image(4000);
    flash[0x200] ^= 1;
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.verdict, IMG_BAD_MAGIC);
    make_image(4000);
    flash[0x204] = 2;
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.verdict, IMG_BAD_VERSION);
    make_image(4000);
    flash[0x206] = 0x06;
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.verdict, IMG_BAD_BOARD);
    make_image(sizeof flash + 1);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.verdict, IMG_BAD_LENGTH);
    make_image(0x21F);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.verdict, IMG_BAD_LENGTH);
    /* the whole flash is the image */
    make_image(sizeof flash);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_VALID);

    /* unstamped builds (erased or zero-filled header): UNCHECKED */
    memset(flash + 0x200, 0xFF, 32);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_UNCHECKED);
    CHECK_EQ(o.verdict, IMG_NO_HEADER);
    memset(flash + 0x200, 0x00, 32);
    img_check(flash, sizeof flash, &o);
    CHECK_EQ(o.state, IMG_UNCHECKED);
    img_check(NULL, 0, &o);
    CHECK_EQ(o.state, IMG_UNCHECKED);
    CHECK_EQ(o.fw_minor, CFG_FW_VERSION_MINOR);
    img_check(flash, 0x100, &o);
    CHECK_EQ(o.state, IMG_INVALID);
    CHECK_EQ(o.verdict, IMG_NO_IMAGE);
}

int main(void)
{
    RUN(test_boot_disarmed);
    RUN(test_arm_rules);
    RUN(test_failsafe_timeline);
    RUN(test_failsafe_without_stream);
    RUN(test_failsafe_big_jump);
    RUN(test_config_failsafe);
    RUN(test_fault);
    RUN(test_tlm_defaults_and_config);
    RUN(test_tlm_periodic);
    RUN(test_tlm_samples);
    RUN(test_image);
    return core_report("test_core_arm");
}
