/*
 * The main loop: app_init() (re)initialises every module; app_poll() is
 * one pass:
 *
 *   1. link: drain the USART and CAN within their budgets; each frame is
 *      dispatched at once (cmd.c), and a SET_OUTPUTS writes the timers in
 *      the same pass;
 *   2. arming stages (hold, failsafe) advanced to now; outputs decided
 *      again if the stage changed (only changed channels reach the PWM
 *      driver);
 *   3. drivers polled (bounded work each), health bits updated, a required
 *      sensor lost while armed triggers the failsafe stage; the link is
 *      drained again (same per-pass budget) so a frame that arrived during
 *      the drivers' work does not wait for the next pass;
 *   4. outputs decided again if step 3 changed what they depend on
 *      (takeover, fresh pilot channels, a sensor fault);
 *   5. telemetry: each stream due or each fresh sample queued behind the
 *      replies (link.h: a reply waits behind at most 160 B of telemetry),
 *      or dropped and counted when the queue is full; nothing waits;
 *   6. a pending REBOOT (telemetry stopped and discarded when it was
 *      accepted) waits for the rings to drain, then resets;
 *   7. loop timing; the watchdog is kicked only if this pass was healthy;
 *   8. a pass that did nothing idles (hal_wait_until) until the earliest
 *      deadline the core knows (next_deadline) or the next interrupt.
 */
#include "app.h"

#include "arm.h"
#include "core.h"
#include "core_cfg.h"
#include "health.h"
#include "out.h"
#include "proto_frame.h"
#include "tlm.h"

core_state core;

/* The longest idle wait, for what only the drivers know the time of (their
 * timeouts: a sensor gone stale, the GPS and IMU start-up steps, the S.BUS
 * frame gap) and for the watchdog kick. 250 us: the drivers see the time at
 * least as often as the emulator's pass grid (engine.tick_us) always gave
 * them, so every timeout is acted on in the same pass as before. */
#ifndef CFG_IDLE_WAIT_MAX_US
#define CFG_IDLE_WAIT_MAX_US 1000u
#endif
_Static_assert(CFG_IDLE_WAIT_MAX_US * 4u <= CFG_WDG_TIMEOUT_MS * 1000u,
               "an idle wait must stay well inside the watchdog period");

static struct {
    uint32_t loop_max_us;    /* since the last STATUS */
    uint64_t busy_us;        /* time of passes that did work, since the last STATUS */
    uint64_t window_start_us;
    uint16_t load_permille;
    bool wdg_started;
    /* IMU_BATCH assembly */
    proto_imu_batch_t batch;
    uint8_t batch_n;
    uint32_t batch_last_t;
    /* load cells: fresh bits since the last LOADCELL */
    uint8_t lc_fresh;
    uint8_t out_source;
    uint16_t pulses[OUT_CHANNELS];
    /* what the outputs were last decided on (app_poll re-decides on change) */
    uint8_t last_inputs;
} a;

/* ---- text helpers ---------------------------------------------------- */

void core_str_init(core_str *s)
{
    s->n = 0;
    s->buf[0] = '\0';
}

void core_str_add(core_str *s, const char *t)
{
    while (*t && s->n + 1 < sizeof s->buf)
        s->buf[s->n++] = *t++;
    s->buf[s->n] = '\0';
}

void core_str_u32(core_str *s, uint32_t v)
{
    char tmp[11];
    int i = 0;
    do {
        tmp[i++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v && i < 10);
    char out[12];
    int j = 0;
    while (i > 0)
        out[j++] = tmp[--i];
    out[j] = '\0';
    core_str_add(s, out);
}

void core_str_hex32(core_str *s, uint32_t v)
{
    static const char hex[] = "0123456789abcdef";
    char out[11];
    out[0] = '0';
    out[1] = 'x';
    for (int i = 0; i < 8; i++)
        out[2 + i] = hex[(v >> (28 - 4 * i)) & 0xFu];
    out[10] = '\0';
    core_str_add(s, out);
}

void core_text(uint8_t severity, const char *text)
{
    proto_text_t t;
    t.severity = severity;
    size_t n = 0;
    while (text[n] && n < sizeof t.text) {
        t.text[n] = (uint8_t)text[n];
        n++;
    }
    t.text_len = (uint8_t)n;
    uint8_t p[PROTO_MAXLEN_TEXT];
    size_t len = proto_pack_text(&t, p);
    for (unsigned i = 0; i < LINK_COUNT; i++) {
        if (link_active((link_id)i))
            (void)link_send((link_id)i, LINK_REPLY, PROTO_ID_TEXT, p, len);
    }
}

/* ---- identity ------------------------------------------------------------ */

static uint32_t capabilities(void)
{
    return (uint32_t)health_present() | (1u << PROTO_CAPABILITY_IMU_BATCH) |
           (1u << PROTO_CAPABILITY_BOOTLOADER) | (1u << PROTO_CAPABILITY_WATCHDOG) |
           (1u << PROTO_CAPABILITY_PASSTHROUGH);
}

void core_send_hello(link_id to, uint8_t session_open)
{
    proto_hello_t h = {
        .proto_version = PROTO_VERSION,
        .catalogue_hash = PROTO_CATALOGUE_HASH,
        .session_open = session_open,
        .fw_major = core.img.fw_major,
        .fw_minor = core.img.fw_minor,
        .fw_patch = core.img.fw_patch,
        .build_id = core.img.build_id,
        .board_id = PROTO_BOARD_ID,
        .board_serial = hal_board_serial(),
        .platform = CFG_PLATFORM,
        .capabilities = capabilities(),
        .image_state = (uint8_t)core.img.state,
        .reset_cause = (uint8_t)core.reset_cause,
    };
    uint8_t p[PROTO_LEN_HELLO];
    size_t n = proto_pack_hello(&h, p);
    (void)link_send(to, LINK_REPLY, PROTO_ID_HELLO, p, n);
}

/* ---- outputs ------------------------------------------------------------------ */

static uint8_t output_inputs_sig(void)
{
    return (uint8_t)((arm_is_armed() ? 1u : 0u) | (arm_flight_active() ? 2u : 0u) |
                     ((unsigned)arm_get_stage() << 2) | (health_takeover() ? 16u : 0u));
}

void core_outputs_update(uint64_t now_us)
{
    (void)now_us;
    const health_sensors *d = &health_dev;
    a.last_inputs = output_inputs_sig();
    out_inputs in = {
        .armed = arm_is_armed(),
        .flight_active = arm_flight_active(),
        .stage = (uint8_t)arm_get_stage(),
        .takeover = health_takeover(),
        .rc = d->rc.sample.channels,
        .rc_count = d->rc.sample.count,
        .passthrough = health_passthrough(),
    };
    a.out_source = (uint8_t)out_resolve(&in, a.pulses);
    out_apply(a.pulses);
}

static void stage_events(unsigned ev)
{
    if (ev & ARM_EV_HOLD)
        core_text(PROTO_SEVERITY_WARNING, "link lost: holding the last outputs");
    if (ev & ARM_EV_FAILSAFE)
        core_text(PROTO_SEVERITY_ERROR, "link lost: failsafe outputs, motors disarmed");
}

/* ---- sensors ---------------------------------------------------------------------- */

static void health_events(void)
{
    uint16_t changed = health_changed();
    uint16_t healthy = health_healthy();
    for (unsigned b = 0; b < 8; b++) {
        if (!((changed >> b) & 1u))
            continue;
        bool ok = (healthy >> b) & 1u;
        core_str t;
        core_str_init(&t);
        core_str_add(&t, health_sensor_name(b));
        core_str_add(&t, ok ? ": healthy" : ": unhealthy (");
        if (!ok) {
            core_str_add(&t, b == 7 ? "silent" : drv_health_name(health_verdict(b)));
            core_str_add(&t, ")");
        }
        /* A required sensor lost while armed: failsafe (README, "sensor faults"). */
        if (!ok && arm_is_armed() && ((arm_required() >> b) & 1u) && CFG_SENSOR_FAULT_FAILSAFE) {
            arm_fault();
            core_str_add(&t, " while armed: failsafe, motors disarmed");
            core_text(PROTO_SEVERITY_ERROR, t.buf);
        } else {
            core_text(ok ? PROTO_SEVERITY_INFO : PROTO_SEVERITY_WARNING, t.buf);
        }
    }
}

/* ---- telemetry ---------------------------------------------------------------------- */

static void send_imu_sample(const imu_sample *sm, uint64_t now_us)
{
    if (core.imu_odr_hz <= 1000) {
        (void)now_us;
        if (!tlm_take(PROTO_ID_IMU, sm->t_us))
            return;
        proto_imu_t m = {.t_us = sm->t_us, .temp = sm->temp};
        for (int i = 0; i < 3; i++) {
            m.accel[i] = sm->accel[i];
            m.gyro[i] = sm->gyro[i];
        }
        uint8_t p[PROTO_LEN_IMU];
        link_send_tlm(PROTO_ID_IMU, p, proto_pack_imu(&m, p));
        return;
    }
    /* Above 1 kHz: eight consecutive samples per IMU_BATCH. A gap (a missed
     * data-ready) restarts the batch, so t0 + k*dt always holds. */
    uint16_t dt = (uint16_t)(1000000u / core.imu_odr_hz);
    if (a.batch_n > 0) {
        uint32_t gap = sm->t_us - a.batch_last_t;
        if (gap > dt + dt / 2u || gap < dt / 2u)
            a.batch_n = 0;
    }
    if (a.batch_n == 0) {
        a.batch.t0_us = sm->t_us;
        a.batch.dt_us = dt;
    }
    for (int i = 0; i < 3; i++) {
        a.batch.accel[a.batch_n * 3 + i] = sm->accel[i];
        a.batch.gyro[a.batch_n * 3 + i] = sm->gyro[i];
    }
    a.batch.temp = sm->temp;
    a.batch_last_t = sm->t_us;
    if (++a.batch_n < 8)
        return;
    a.batch_n = 0;
    if (!tlm_take(PROTO_ID_IMU_BATCH, a.batch.t0_us))
        return;
    uint8_t p[PROTO_LEN_IMU_BATCH];
    link_send_tlm(PROTO_ID_IMU_BATCH, p, proto_pack_imu_batch(&a.batch, p));
}

static void send_gps(const gps_sample *g)
{
    if (!tlm_take(PROTO_ID_GPS, g->t_us))
        return;
    proto_gps_t m = {
        .t_us = g->t_us, .itow_ms = g->itow_ms, .year = g->year, .month = g->month, .day = g->day,
        .hour = g->hour, .minute = g->minute, .second = g->second, .valid = g->valid,
        .fix_type = g->fix_type, .flags = g->flags, .num_sv = g->num_sv, .source = g->source,
        .lon = g->lon, .lat = g->lat, .height = g->height, .hmsl = g->hmsl, .h_acc = g->h_acc,
        .v_acc = g->v_acc, .vel_n = g->vel_n, .vel_e = g->vel_e, .vel_d = g->vel_d,
        .s_acc = g->s_acc, .pdop = g->pdop,
    };
    uint8_t p[PROTO_LEN_GPS];
    link_send_tlm(PROTO_ID_GPS, p, proto_pack_gps(&m, p));
}

static void send_range(const sonar_sample *r)
{
    if (!tlm_take(PROTO_ID_RANGE, r->t_us))
        return;
    proto_range_t m = {.t_us = r->t_us, .distance = r->distance_mm, .quality = r->quality,
                       .status = r->status};
    uint8_t p[PROTO_LEN_RANGE];
    link_send_tlm(PROTO_ID_RANGE, p, proto_pack_range(&m, p));
}

static void send_loadcell(uint32_t t_us)
{
    if (!tlm_take(PROTO_ID_LOADCELL, t_us))
        return;
    const health_sensors *d = &health_dev;
    proto_loadcell_t m = {.t_us = t_us, .status = a.lc_fresh};
    for (unsigned ch = 0; ch < HEALTH_LOADCELLS; ch++) {
        m.raw[ch] = d->hx[ch].sample.raw;
        m.value[ch] = d->hx[ch].sample.value;
        if (d->hx[ch].tared)
            m.status |= (uint8_t)(1u << (4 + ch));
    }
    a.lc_fresh = 0;
    uint8_t p[PROTO_LEN_LOADCELL];
    link_send_tlm(PROTO_ID_LOADCELL, p, proto_pack_loadcell(&m, p));
}

static uint8_t status_flags(void)
{
    uint8_t f = 0;
    if (core.img.state == IMG_VALID)
        f |= 0x01u;
    if (core.session_open)
        f |= 0x02u;
    if (health_takeover())
        f |= 0x04u;
    if (a.wdg_started)
        f |= 0x08u;
    return f;
}

static void send_status(uint64_t now_us)
{
    const health_sensors *d = &health_dev;
    link_counters lc;
    link_counters_get(&lc);
    uint64_t window = now_us - a.window_start_us;
    if (window > 0) {
        uint64_t pm = a.busy_us * 1000u / window;
        a.load_permille = (uint16_t)(pm > 1000u ? 1000u : pm);
    }
    proto_status_t m = {
        .uptime_ms = (uint32_t)((now_us - core.boot_us) / 1000u),
        .arm_state = arm_is_armed() ? PROTO_ARM_ARMED : PROTO_ARM_DISARMED,
        .failsafe = (uint8_t)arm_get_stage(),
        .output_source = a.out_source,
        .reset_cause = (uint8_t)core.reset_cause,
        .sensors_present = health_present(),
        .sensors_healthy = health_healthy(),
        .frames_ok = lc.frames_ok,
        .crc_errors = drv_sat16(lc.crc_errors),
        .seq_gaps = drv_sat16(lc.seq_gaps),
        .decode_errors = drv_sat16(lc.decode_errors),
        .rx_overruns = drv_sat16(lc.rx_overruns),
        .tx_dropped = drv_sat16(lc.tx_dropped),
        .outputs_clamped = out_clamped_count(),
        .outputs_rejected = out_rejected_count(),
        .failsafe_events = arm_failsafe_events(),
        .loop_max_us = (uint16_t)(a.loop_max_us > 0xFFFFu ? 0xFFFFu : a.loop_max_us),
        .load_permille = a.load_permille,
        .battery_mv = drv_sat16(d->power.sample.voltage_mv),
        .imu_errors = drv_sat16(imu_errors(&d->imu)),
        .gps_errors = drv_sat16(gps_errors(&d->gps)),
        .range_errors = drv_sat16(sonar_errors(&d->sonar)),
        .loadcell_errors = drv_sat16(health_loadcell_errors()),
        .rc_errors = drv_sat16(rc_errors(&d->rc)),
        .flags = status_flags(),
    };
    a.loop_max_us = 0;
    a.busy_us = 0;
    a.window_start_us = now_us;
    uint8_t p[PROTO_LEN_STATUS];
    link_send_tlm(PROTO_ID_STATUS, p, proto_pack_status(&m, p));
}

static void send_periodic(uint64_t now_us)
{
    const health_sensors *d = &health_dev;
    uint32_t t32 = (uint32_t)now_us;
    if (tlm_due(PROTO_ID_STATUS, now_us))
        send_status(now_us);
    if (tlm_due(PROTO_ID_RPM, now_us)) {
        proto_rpm_t m = {.t_us = t32, .stale = 0};
        for (unsigned i = 0; i < HEALTH_RPMS; i++) {
            m.rpm[i] = d->rpm[i].sample.rpm;
            if (d->rpm[i].sample.stale || !drv_health_ok(d->rpm[i].health))
                m.stale |= (uint8_t)(1u << i);
        }
        uint8_t p[PROTO_LEN_RPM];
        link_send_tlm(PROTO_ID_RPM, p, proto_pack_rpm(&m, p));
    }
    if (tlm_due(PROTO_ID_POWER, now_us)) {
        const power_sample *ps = &d->power.sample;
        int32_t ca = ps->current_ma / 10;
        proto_power_t m = {
            .t_us = ps->t_us,
            .voltage = drv_sat16(ps->voltage_mv),
            .current = (int16_t)(ca > 32767 ? 32767 : (ca < -32768 ? -32768 : ca)),
            .consumed = ps->consumed_mah > 0.0f ? (uint32_t)ps->consumed_mah : 0u,
        };
        uint8_t p[PROTO_LEN_POWER];
        link_send_tlm(PROTO_ID_POWER, p, proto_pack_power(&m, p));
    }
    if (tlm_due(PROTO_ID_OUTPUTS, now_us)) {
        proto_outputs_t m = {.t_us = t32, .source = a.out_source, .armed = arm_is_armed() ? 1 : 0,
                             .clamped_mask = out_clamped_mask()};
        for (uint8_t ch = 0; ch < OUT_CHANNELS; ch++)
            m.pulse_us[ch] = out_read(ch);
        uint8_t p[PROTO_LEN_OUTPUTS];
        link_send_tlm(PROTO_ID_OUTPUTS, p, proto_pack_outputs(&m, p));
    }
    if (tlm_due(PROTO_ID_RC_INPUT, now_us)) {
        const rc_sample *r = &d->rc.sample;
        proto_rc_input_t m = {.t_us = r->t_us, .count = r->count, .signal = r->signal,
                              .protocol = (uint8_t)d->rc.cfg.protocol,
                              .takeover = health_takeover() ? 1 : 0};
        for (unsigned i = 0; i < RC_MAX_CHANNELS; i++)
            m.channels[i] = r->channels[i];
        uint8_t p[PROTO_LEN_RC_INPUT];
        link_send_tlm(PROTO_ID_RC_INPUT, p, proto_pack_rc_input(&m, p));
    }
}

static void send_samples(uint32_t fresh, uint64_t now_us)
{
    const health_sensors *d = &health_dev;
    if (fresh & HEALTH_IMU)
        send_imu_sample(&d->imu.sample, now_us);
    if (fresh & HEALTH_GPS)
        send_gps(&d->gps.sample);
    if (fresh & HEALTH_RANGE)
        send_range(&d->sonar.sample);
    if (fresh & (HEALTH_NEW_LC(0) | HEALTH_NEW_LC(1))) {
        uint32_t t = 0;
        for (unsigned ch = 0; ch < HEALTH_LOADCELLS; ch++) {
            if (fresh & HEALTH_NEW_LC(ch)) {
                a.lc_fresh |= (uint8_t)(1u << ch);
                t = d->hx[ch].sample.t_us;
            }
        }
        send_loadcell(t);
    }
}

/* ---- reboot ---------------------------------------------------------------------- */

/* The HAL has no "transmission complete" query, so after the ring is empty
 * (the last byte handed to the UART's data register) the board waits
 * CFG_REBOOT_GRACE_US (1 ms: 92 character times at 921600 baud, for the
 * 2 characters in the data and shift registers, and the CAN mailboxes'
 * 3 frames of 130 us) before the reset. The drain itself is bounded
 * (CFG_REBOOT_FLUSH_MAX_US) so a stuck line cannot keep the board up. */
static void reboot_step(uint64_t now_us)
{
    if (!core.reboot_pending)
        return;
    link_flush();
    if (!core.reboot_drained && (link_tx_idle() || now_us - core.reboot_t0_us >= CFG_REBOOT_FLUSH_MAX_US)) {
        core.reboot_drained = true;
        core.reboot_drained_us = now_us;
    }
    if (core.reboot_drained && now_us - core.reboot_drained_us >= CFG_REBOOT_GRACE_US) {
        if (core.reboot_mode == PROTO_REBOOT_MODE_BOOTLOADER)
            hal_reboot_to_bootloader();
        else
            hal_reboot();
    }
}

/* ---- entry points -------------------------------------------------------------------- */

static void link_frame(link_id from, const proto_rx_event *ev, uint64_t t_us)
{
    cmd_on_frame(from, ev, t_us);
}

/* Serves the link between slow drivers (within the pass's budget). */
static size_t between_taken;
static void serve_link(void)
{
    between_taken += link_poll(link_frame);
}

/* The earliest board time at which a pass may have something to do that
 * no interrupt announces: a periodic telemetry stream, a link-loss stage, a
 * power sample, the drivers' own timeouts (bounded by CFG_IDLE_WAIT_MAX_US).
 * Bytes, edges and frames arrive by interrupt. */
static uint64_t next_deadline(uint64_t now)
{
    uint64_t d = now + CFG_IDLE_WAIT_MAX_US;
    uint64_t t = tlm_next_due_us();
    if (t < d)
        d = t;
    t = arm_next_stage_us();
    if (t < d)
        d = t;
    const power_dev *p = &health_dev.power;
    if (p->started) {
        uint32_t period = p->cfg.period_us ? p->cfg.period_us : 10000u;
        uint32_t el = (uint32_t)now - p->t_last_us;
        t = now + (el < period ? period - el : 0u);
        if (t < d)
            d = t;
    } else {
        d = now;
    }
    return d;
}

void app_init(void)
{
    uint64_t now = hal_time_us64();
    core.session_open = false;
    core.reset_cause = hal_reset_cause_get();
    core.imu_odr_hz = CFG_IMU_ODR_HZ;
    core.reboot_pending = false;
    core.reboot_drained = false;
    core.boot_us = now;
    core.wrong_version_told = false;
    img_check(hal_image_base(), hal_image_max_size(), &core.img);

    a.loop_max_us = 0;
    a.busy_us = 0;
    a.window_start_us = now;
    a.load_permille = 0;
    a.batch_n = 0;
    a.lc_fresh = 0;
    a.out_source = 0;
    a.last_inputs = 0xFF;

    arm_init();
    out_init();
    tlm_init();
    tlm_set_imu_odr(CFG_IMU_ODR_HZ);
    link_init();
    health_init((uint32_t)now);
    core_outputs_update(now);

    core_send_hello(LINK_UART, 0);
    if (core.reset_cause == HAL_RESET_WATCHDOG)
        core_text(PROTO_SEVERITY_ERROR, "reset by the watchdog: outputs safe, disarmed");
    else if (core.reset_cause == HAL_RESET_BROWNOUT)
        core_text(PROTO_SEVERITY_ERROR, "reset by a brown-out: outputs safe, disarmed");
    if (core.img.state == IMG_INVALID) {
        core_str t;
        core_str_init(&t);
        core_str_add(&t, "image self-check failed: ");
        core_str_add(&t, img_verdict_name(core.img.verdict));
        core_str_add(&t, "; arming refused");
        core_text(PROTO_SEVERITY_ERROR, t.buf);
    }
    hal_watchdog_start(CFG_WDG_TIMEOUT_MS);
    a.wdg_started = true;
    hal_watchdog_kick();
}

void app_poll(void)
{
    uint64_t t0 = hal_time_us64();

    uint32_t tx0 = link_tx_frames();
    link_pass_begin();
    size_t taken = link_poll(link_frame);

    /* The outputs are decided again whenever what they depend on changed:
     * a command (cmd.c decides at once), the arming stage, the takeover, or
     * fresh pilot channels under takeover. */
    uint64_t now = hal_time_us64();
    stage_events(arm_update(now));
    if (output_inputs_sig() != a.last_inputs)
        core_outputs_update(now);

    uint64_t last_can = link_last_valid_us(LINK_CAN);
    bool can_ok = link_active(LINK_CAN) && now - last_can <= 1000000u;
    /* The drivers may take a while (an HX711 read bit-bangs for about
     * 50 us): the link is drained after each slow driver and again after
     * all of them, so a SET_OUTPUTS that arrived meanwhile reaches the
     * timers in this pass (within what is left of the pass's budget). */
    between_taken = 0;
    uint32_t fresh = health_poll((uint32_t)now, can_ok, serve_link);
    health_events();
    taken += between_taken + link_poll(link_frame);

    now = hal_time_us64();
    stage_events(arm_update(now));
    if (output_inputs_sig() != a.last_inputs || ((fresh & HEALTH_RC) && health_takeover()))
        core_outputs_update(now);

    if (!core.reboot_pending) {
        send_samples(fresh, now);
        send_periodic(now);
    }
    link_flush();
    reboot_step(now);

    uint64_t t1 = hal_time_us64();
    uint64_t pass = t1 - t0;
    if (pass > a.loop_max_us)
        a.loop_max_us = pass > 0xFFFFFFFFu ? 0xFFFFFFFFu : (uint32_t)pass;
    /* Load: the share of time spent in passes that had something to do
     * (bytes, samples, frames to send). A spinning loop's idle passes are
     * not load, so the figure means the same on the chip and the host. */
    if (taken > 0 || fresh != 0 || link_tx_frames() != tx0)
        a.busy_us += pass;
    /* Healthy pass: it ended within CFG_WDG_PASS_MAX_US of its start. A
     * hung loop never gets here; a pass stretched by a stuck driver or bus
     * does not kick, so a run of them resets the board. */
    if (pass <= CFG_WDG_PASS_MAX_US)
        hal_watchdog_kick();
    /* Idle until something can happen. Input a bounded pass left unread
     * ends the wait at once (the port sees its rings and queues, as the
     * chip's pending interrupts would); output queued in the core for ring
     * room, or a pending REBOOT, keeps the loop running: that room comes
     * from the transmit interrupt, which the port need not treat as a wake. */
    if (!core.reboot_pending && !link_tx_backlog())
        hal_wait_until(next_deadline(t1));
}

void app_notice(uint8_t severity, const char *text)
{
    core_text(severity, text);
}
