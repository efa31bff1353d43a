/*
 * Command dispatch: every host frame that reached a verdict at SPEC.md 2
 * steps 5-7 is answered as SPEC.md 3 says. Order of judgement for a
 * command: session (NO_SESSION), a pending reboot (BUSY), its magic
 * (BAD_MAGIC, detail = the magic's field index), the armed state for
 * commands refused while armed (REFUSED_SAFETY, detail ARMED), its fields
 * (OUT_OF_RANGE, detail = the first offending field index), then the
 * command's own conditions (ARM's refuse_reason, TARE's BUSY).
 *
 * NOT_ARMED is in the catalogue for commands that need the armed state; no
 * version-1 command does, so this board never sends it.
 */
#include <math.h>

#include "arm.h"
#include "core.h"
#include "core_cfg.h"
#include "health.h"
#include "out.h"
#include "proto_frame.h"
#include "tlm.h"

static void reply_ack(link_id to, uint8_t id, uint8_t seq)
{
    proto_ack_t a = {.msg_id = id, .seq = seq};
    uint8_t p[PROTO_LEN_ACK];
    size_t n = proto_pack_ack(&a, p);
    (void)link_send(to, LINK_REPLY, PROTO_ID_ACK, p, n);
}

static void reply_nack(link_id to, uint8_t id, uint8_t seq, uint8_t err, uint8_t detail)
{
    proto_nack_t m = {.msg_id = id, .seq = seq, .error = err, .detail = detail};
    uint8_t p[PROTO_LEN_NACK];
    size_t n = proto_pack_nack(&m, p);
    (void)link_send(to, LINK_REPLY, PROTO_ID_NACK, p, n);
}

static void on_hello_req(link_id from, const proto_hello_req_t *m)
{
    bool match = m->proto_version == PROTO_VERSION && m->catalogue_hash == PROTO_CATALOGUE_HASH;
    core_send_hello(from, match ? 1 : 0);
    if (match && !core.session_open)
        core_text(PROTO_SEVERITY_INFO, "session open");
    if (!match) {
        core_str t;
        core_str_init(&t);
        core_str_add(&t, "catalogue mismatch: host v");
        core_str_u32(&t, m->proto_version);
        core_str_add(&t, " hash ");
        core_str_hex32(&t, m->catalogue_hash);
        core_str_add(&t, ", board v");
        core_str_u32(&t, PROTO_VERSION);
        core_str_add(&t, " hash ");
        core_str_hex32(&t, PROTO_CATALOGUE_HASH);
        core_str_add(&t, "; session closed");
        core_text(PROTO_SEVERITY_WARNING, t.buf);
    }
    core.session_open = match;
}

static void on_timesync(link_id from, const proto_timesync_req_t *m, uint64_t t_us)
{
    proto_timesync_t r = {.host_time_ns = m->host_time_ns, .board_time_us = t_us};
    uint8_t p[PROTO_LEN_TIMESYNC];
    size_t n = proto_pack_timesync(&r, p);
    (void)link_send(from, LINK_REPLY, PROTO_ID_TIMESYNC, p, n);
}

static void on_set_outputs(const proto_set_outputs_t *m, uint64_t t_us)
{
    if (!core.session_open) {
        out_reject(m->mask);
        return;
    }
    if (arm_note_set_outputs(t_us) & ARM_EV_RECOVERED)
        core_text(PROTO_SEVERITY_NOTICE, "link restored: host drives the outputs");
    out_command(m->mask, m->pulse_us, arm_is_armed(), health_takeover());
    /* Apply at once: the new compare values are written while the frame
     * is dispatched (the SET_OUTPUTS latency path). */
    core_outputs_update(t_us);
}

/* Says why ARM was refused, naming the sensors for SENSOR_UNHEALTHY. */
static void text_arm_refused(arm_refuse r)
{
    static const char *const why[] = {
        "", "already armed", "link not live (no valid frame within hold_ms before ARM)",
        "a motor channel is not commanded at its disarmed value", "required sensor unhealthy:",
        "pilot takeover active", "failsafe stage active (send SET_OUTPUTS first)",
        "image self-check failed",
    };
    core_str t;
    core_str_init(&t);
    core_str_add(&t, "ARM refused: ");
    core_str_add(&t, (unsigned)r < sizeof why / sizeof why[0] ? why[r] : "?");
    if (r == ARM_REFUSE_SENSOR_UNHEALTHY) {
        uint16_t missing = (uint16_t)(arm_required() & ~health_healthy());
        for (unsigned b = 0; b < 8; b++) {
            if (!((missing >> b) & 1u))
                continue;
            core_str_add(&t, " ");
            core_str_add(&t, health_sensor_name(b));
            core_str_add(&t, " (");
            core_str_add(&t, b == 7 ? "silent" : drv_health_name(health_verdict(b)));
            core_str_add(&t, ")");
        }
    }
    core_text(PROTO_SEVERITY_WARNING, t.buf);
}

/* Returns the NACK error (0 = ACK) and sets *detail. */
static uint8_t run_command(uint8_t id, const proto_msg_t *m, uint64_t t_us, uint8_t *detail)
{
    uint8_t bad = 0;
    bool armed = arm_is_armed();
    *detail = 0;
    switch (id) {
    case PROTO_ID_ARM: {
        if (m->arm.magic != PROTO_ARM_MAGIC)
            return PROTO_NACK_BAD_MAGIC;
        arm_inputs in = {
            .takeover = health_takeover(),
            .motors_at_disarmed = out_motors_at_disarmed(),
            .sensors_healthy = health_healthy(),
            .image_invalid = core.img.state == IMG_INVALID,
        };
        arm_refuse r = arm_request(t_us, &in);
        if (r != ARM_REFUSE_NONE) {
            text_arm_refused(r);
            *detail = (uint8_t)r;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (!armed) {
            core_text(PROTO_SEVERITY_NOTICE, "armed");
            core_outputs_update(t_us);
        }
        return 0;
    }
    case PROTO_ID_CONFIG_OUTPUTS: {
        const proto_config_outputs_t *c = &m->config_outputs;
        out_channel_cfg oc = {.kind = c->kind, .min_us = c->min_us, .max_us = c->max_us,
                              .neutral_us = c->neutral_us, .failsafe_us = c->failsafe_us,
                              .disarmed_us = c->disarmed_us, .rate_group = c->rate_group};
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (out_config_channel(c->channel, &oc, &bad) != 0) {
            *detail = bad;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        core_outputs_update(t_us);
        return 0;
    }
    case PROTO_ID_CONFIG_OUTPUT_RATE:
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (out_config_rate(m->config_output_rate.group, m->config_output_rate.rate_hz, &bad) != 0) {
            *detail = bad;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        core_outputs_update(t_us);
        return 0;
    case PROTO_ID_CONFIG_STREAMS:
        if (tlm_set_rate(m->config_streams.msg_id, m->config_streams.rate_hz, &bad) != 0) {
            *detail = bad;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        return 0;
    case PROTO_ID_CONFIG_FAILSAFE:
        if (arm_config_failsafe(m->config_failsafe.hold_ms, m->config_failsafe.failsafe_ms, &bad) != 0) {
            *detail = bad;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        return 0;
    case PROTO_ID_CONFIG_RC: {
        const proto_config_rc_t *c = &m->config_rc;
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (health_config_rc(c->protocol, c->takeover_channel, c->takeover_threshold_us,
                             c->passthrough, &bad, (uint32_t)t_us) != 0) {
            *detail = bad;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        return 0;
    }
    case PROTO_ID_CONFIG_LOADCELL: {
        const proto_config_loadcell_t *c = &m->config_loadcell;
        if (c->channel >= HEALTH_LOADCELLS)
            return PROTO_NACK_OUT_OF_RANGE;
        if (!isfinite(c->scale) || c->scale == 0.0f) {
            *detail = 1;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        hx711_set_scale(&health_dev.hx[c->channel], c->scale);
        return 0;
    }
    case PROTO_ID_CONFIG_RPM: {
        const proto_config_rpm_t *c = &m->config_rpm;
        if (c->channel >= HEALTH_RPMS)
            return PROTO_NACK_OUT_OF_RANGE;
        if (rpm_set_ppr(&health_dev.rpm[c->channel], c->pulses_per_rev) != 0) {
            *detail = 1;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        return 0;
    }
    case PROTO_ID_CONFIG_ARMING:
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (m->config_arming.required_sensors & (uint16_t)~HEALTH_ALL)
            return PROTO_NACK_OUT_OF_RANGE;
        arm_set_required(m->config_arming.required_sensors);
        return 0;
    case PROTO_ID_CONFIG_IMU:
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (!imu_odr_supported(m->config_imu.odr_hz))
            return PROTO_NACK_OUT_OF_RANGE;
        if (imu_set_odr(&health_dev.imu, m->config_imu.odr_hz, (uint32_t)t_us) != 0)
            return PROTO_NACK_OUT_OF_RANGE;
        core.imu_odr_hz = m->config_imu.odr_hz;
        tlm_set_imu_odr(m->config_imu.odr_hz);
        return 0;
    case PROTO_ID_TARE: {
        const proto_tare_t *c = &m->tare;
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (c->mask == 0 || (c->mask & ~0x03u))
            return PROTO_NACK_OUT_OF_RANGE;
        if (c->samples == 0) {
            *detail = 1;
            return PROTO_NACK_OUT_OF_RANGE;
        }
        for (unsigned ch = 0; ch < HEALTH_LOADCELLS; ch++) {
            if (((c->mask >> ch) & 1u) && hx711_taring(&health_dev.hx[ch]))
                return PROTO_NACK_BUSY;
        }
        for (unsigned ch = 0; ch < HEALTH_LOADCELLS; ch++) {
            if ((c->mask >> ch) & 1u)
                (void)hx711_tare(&health_dev.hx[ch], c->samples);
        }
        return 0;
    }
    case PROTO_ID_REBOOT:
        if (m->reboot.magic != PROTO_REBOOT_MAGIC) {
            *detail = 1;
            return PROTO_NACK_BAD_MAGIC;
        }
        if (armed) {
            *detail = ARM_REFUSE_ARMED;
            return PROTO_NACK_REFUSED_SAFETY;
        }
        if (m->reboot.mode > PROTO_REBOOT_MODE_BOOTLOADER)
            return PROTO_NACK_OUT_OF_RANGE;
        core.reboot_pending = true;
        core.reboot_mode = m->reboot.mode;
        core.reboot_t0_us = t_us;
        core.reboot_drained = false;
        link_tlm_stop(); /* only replies between the ACK and the reset */
        core_text(PROTO_SEVERITY_NOTICE, m->reboot.mode ? "rebooting to the ROM bootloader" : "rebooting");
        return 0;
    default:
        return PROTO_NACK_UNSUPPORTED;
    }
}

void cmd_on_frame(link_id from, const proto_rx_event *ev, uint64_t t_us)
{
    if (ev->result == PROTO_RX_UNKNOWN_ID) {
        arm_note_frame(t_us);
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_UNKNOWN_MESSAGE, 0);
        return;
    }
    if (ev->result == PROTO_RX_BAD_LENGTH) {
        arm_note_frame(t_us);
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_BAD_LENGTH, 0);
        return;
    }
    if (ev->result == PROTO_RX_WRONG_VERSION && !core.wrong_version_told) {
        /* intact frames of another protocol version: say so once per boot */
        core.wrong_version_told = true;
        core_str t;
        core_str_init(&t);
        core_str_add(&t, "frames of protocol version ");
        core_str_u32(&t, ev->version);
        core_str_add(&t, " received; this board speaks version ");
        core_str_u32(&t, PROTO_VERSION);
        core_text(PROTO_SEVERITY_WARNING, t.buf);
    }
    if (ev->result != PROTO_RX_MESSAGE)
        return; /* steps 1-4: counted by the decoder, cannot be attributed */

    arm_note_frame(t_us);
    const proto_msg_info_t *info = proto_msg_info(ev->id);
    proto_msg_t m;
    if (info == NULL || proto_unpack(ev->id, ev->payload, ev->len, &m) != PROTO_OK) {
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_BAD_LENGTH, 0);
        return;
    }
    if (info->direction != PROTO_DIRECTION_HOST_TO_BOARD) {
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_UNSUPPORTED, 0);
        return;
    }
    switch (ev->id) {
    case PROTO_ID_HELLO_REQ:
        on_hello_req(from, &m.hello_req);
        return;
    case PROTO_ID_TIMESYNC_REQ:
        on_timesync(from, &m.timesync_req, t_us);
        return;
    case PROTO_ID_SET_OUTPUTS:
        on_set_outputs(&m.set_outputs, t_us);
        return;
    case PROTO_ID_DISARM: {
        bool was = arm_is_armed();
        arm_disarm();
        core_outputs_update(t_us);
        reply_ack(from, ev->id, ev->seq);
        if (was)
            core_text(PROTO_SEVERITY_NOTICE, "disarmed by the host");
        return;
    }
    default:
        break;
    }
    /* REBOOT needs no session (SPEC.md 3.3): a host of any catalogue must be
     * able to reach the ROM bootloader to replace this firmware. Its magic
     * and the armed check in run_command() still apply. */
    if (!core.session_open && ev->id != PROTO_ID_REBOOT) {
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_NO_SESSION, 0);
        return;
    }
    if (core.reboot_pending) {
        reply_nack(from, ev->id, ev->seq, PROTO_NACK_BUSY, 0);
        return;
    }
    uint8_t detail = 0;
    uint8_t err = run_command(ev->id, &m, t_us, &detail);
    if (err == 0)
        reply_ack(from, ev->id, ev->seq);
    else
        reply_nack(from, ev->id, ev->seq, err, detail);
}
