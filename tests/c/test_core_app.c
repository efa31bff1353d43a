/* The whole firmware (core + drivers + host port) driven through its host
 * link, as a host and the outside world would: handshake, every NACK,
 * arming, the failsafe timeline to the microsecond of board time, clamping,
 * floods and garbage on the link, pilot takeover, REBOOT, the watchdog,
 * CAN, the image self-check and sensor faults while armed.
 *
 * Board time advances only when this test says so (hp_time_advance) and
 * by hal_delay_us (the HX711 bit-banging); app_poll() runs once per step. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "app.h"
#include "core_cfg.h"
#include "host_port.h"
#include "proto_frame.h"
#include "test_core_util.h"
#include "arm.h"
#include "gps_ublox.h"
#include "link.h"
#include "out.h"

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

/* ---- an ICM-42688-P register model on the SPI bus --------------------- */

static struct {
    uint8_t regs[128];
    bool on;      /* answers on the bus */
    bool drdy;    /* data-ready edges every 1 ms */
    bool frozen;  /* data registers stop changing */
    uint32_t n;
    uint32_t stall_us; /* each transfer stretches board time (a stuck bus) */
} imu;

static void imu_reset_regs(void)
{
    memset(imu.regs, 0, sizeof imu.regs);
    imu.regs[0x75] = 0x47;
}

static int imu_xfer(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)ctx;
    if (imu.stall_us)
        (void)hp_time_advance(imu.stall_us);
    if (!imu.on) {
        memset(rx, 0xFF, n);
        return 0;
    }
    uint8_t reg = tx[0] & 0x7Fu;
    rx[0] = 0;
    if (tx[0] & 0x80u) {
        for (size_t i = 1; i < n; i++)
            rx[i] = imu.regs[(reg + i - 1) & 0x7Fu];
    } else {
        for (size_t i = 1; i < n; i++) {
            uint8_t r = (uint8_t)((reg + i - 1) & 0x7Fu);
            if (r == 0x11 && (tx[i] & 1u))
                imu_reset_regs();
            else
                imu.regs[r] = tx[i];
        }
    }
    return 0;
}

static void imu_tick(void)
{
    if (!imu.on || !imu.drdy)
        return;
    if (!imu.frozen) {
        imu.n++;
        for (int i = 0; i < 14; i++)
            imu.regs[0x1D + i] = (uint8_t)(imu.n * 3u + (unsigned)i * 17u + 1u);
        imu.regs[0x1F] = 0x08; /* accel x: a plausible, non-zero value */
    }
    (void)hp_edge_push(HAL_EDGES_IMU_DRDY, (uint32_t)hp_time_now(), true);
}

/* ---- received frames ------------------------------------------------------ */

typedef struct {
    uint8_t id;
    uint8_t seq;
    uint64_t t_us; /* board time when drained */
    bool can;      /* came over CAN */
    proto_msg_t m;
} rx_msg;

#define RX_MAX 20000
static rx_msg rxm[RX_MAX];
static size_t rxn;
static proto_rx host_rx;
static proto_rx can_rx;
static uint8_t host_seq;
static uint8_t can_seq;

static void take(proto_rx *rx, const uint8_t *b, size_t n)
{
    while (n > 0) {
        proto_rx_event ev;
        size_t used = proto_rx_feed(rx, b, n, &ev);
        b += used;
        n -= used;
        if (ev.result == PROTO_RX_MESSAGE && rxn < RX_MAX) {
            rx_msg *r = &rxm[rxn++];
            r->id = ev.id;
            r->seq = ev.seq;
            r->t_us = hp_time_now();
            r->can = rx == &can_rx;
            CHECK_EQ(proto_unpack(ev.id, ev.payload, ev.len, &r->m), PROTO_OK);
        } else if (ev.result != PROTO_RX_NONE && ev.result != PROTO_RX_MESSAGE) {
            fprintf(stderr, "board sent a bad frame: %s\n", proto_rx_result_name(ev.result));
            CHECK(0);
        }
    }
}

static void drain(void)
{
    uint8_t b[4096];
    size_t n;
    while ((n = hp_stream_drain(HP_STREAM_HOST, b, sizeof b)) > 0)
        take(&host_rx, b, n);
}

static size_t can_frames_out;

static void drain_can(void)
{
    hal_can_frame f;
    while (hp_can_drain(&f)) {
        CHECK_EQ(f.id, 0x7A1);
        CHECK(f.len >= 1 && f.len <= 8);
        can_frames_out++;
        take(&can_rx, f.data, f.len);
    }
}

static size_t count_id(uint8_t id, size_t from)
{
    size_t c = 0;
    for (size_t i = from; i < rxn; i++)
        c += rxm[i].id == id;
    return c;
}

static const rx_msg *last_id(uint8_t id)
{
    for (size_t i = rxn; i > 0; i--) {
        if (rxm[i - 1].id == id)
            return &rxm[i - 1];
    }
    return NULL;
}

static bool text_seen(const char *needle, size_t from)
{
    for (size_t i = from; i < rxn; i++) {
        if (rxm[i].id != PROTO_ID_TEXT)
            continue;
        char t[201];
        memcpy(t, rxm[i].m.text.text, rxm[i].m.text.text_len);
        t[rxm[i].m.text.text_len] = '\0';
        if (strstr(t, needle))
            return true;
    }
    return false;
}

/* ---- the board ---------------------------------------------------------------- */

static hp_run_result last_run;

/* An S.BUS receiver sending a frame every 14 ms while rc_on. */
static struct {
    bool on;
    uint16_t us[16];
    uint8_t flags;
    uint64_t last_us;
} rcx;
static void sbus_send(const uint16_t us[16], uint8_t flags);

static void rc_tick(void)
{
    if (rcx.on && hp_time_now() - rcx.last_us >= 14000) {
        sbus_send(rcx.us, rcx.flags);
        rcx.last_us = hp_time_now();
    }
}

static void poll_once(void)
{
    last_run = hp_run0(app_poll);
    drain();
    drain_can();
}

/* Advances board time by ms milliseconds in 1 ms steps, one pass each. */
static void run_ms(unsigned ms)
{
    for (unsigned i = 0; i < ms && last_run == HP_RUN_RETURNED; i++) {
        (void)hp_time_advance(1000);
        imu_tick();
        rc_tick();
        poll_once();
    }
}

/* Runs 1 ms passes up to t (board time), the last step shorter. */
static void run_until(uint64_t t)
{
    while (hp_time_now() + 1000 <= t)
        run_ms(1);
    if (hp_time_now() < t)
        (void)hp_time_advance(t - hp_time_now());
    poll_once();
}

static void boot(void)
{
    hp_power_on();
    hp_time_set(1000000); /* 1 s after power-on */
    memset(&imu, 0, sizeof imu);
    memset(&rcx, 0, sizeof rcx);
    imu_reset_regs();
    /* no HX711 fitted: DOUT pulled up, never ready */
    hp_gpio_set_input(HAL_PIN_HX711_0_DOUT, true);
    hp_gpio_set_input(HAL_PIN_HX711_1_DOUT, true);
    hp_spi_attach(imu_xfer, NULL);
    rxn = 0;
    proto_rx_init(&host_rx);
    proto_rx_init(&can_rx);
    host_seq = 0;
    can_seq = 0;
    last_run = HP_RUN_RETURNED;
    CHECK_EQ(hp_run0(app_init), HP_RUN_RETURNED);
    drain();
}

static void boot_with_imu(void)
{
    boot();
    imu.on = true;
    imu.drdy = true;
    run_ms(120); /* probe, reset, configure, gyro start-up (45 ms) */
}

static void send_raw(const uint8_t *b, size_t n)
{
    CHECK_EQ(hp_stream_inject(HP_STREAM_HOST, b, n), n);
}

static uint8_t send(uint8_t id, const uint8_t *payload, size_t n)
{
    uint8_t w[PROTO_FRAME_MAX_WIRE];
    uint8_t seq = host_seq++;
    size_t len = proto_encode_frame(w, sizeof w, seq, id, payload, n);
    CHECK(len > 0);
    send_raw(w, len);
    return seq;
}

static uint8_t send_msg(uint8_t id, const proto_msg_t *m)
{
    uint8_t p[PROTO_MAX_PAYLOAD];
    size_t n = proto_pack(id, m, p);
    CHECK(n != PROTO_PACK_ERROR);
    return send(id, p, n);
}

typedef struct {
    bool answered;
    bool ack;
    uint8_t error;
    uint8_t detail;
} reply;

/* Sends a command, runs one pass, returns the ACK/NACK that names it. */
static reply command(uint8_t id, const proto_msg_t *m)
{
    size_t from = rxn;
    uint8_t seq = send_msg(id, m);
    (void)hp_time_advance(100);
    poll_once();
    reply r = {false, false, 0, 0};
    unsigned answers = 0;
    for (size_t i = from; i < rxn; i++) {
        if (rxm[i].id == PROTO_ID_ACK && rxm[i].m.ack.msg_id == id && rxm[i].m.ack.seq == seq) {
            r.answered = r.ack = true;
            answers++;
        }
        if (rxm[i].id == PROTO_ID_NACK && rxm[i].m.nack.msg_id == id && rxm[i].m.nack.seq == seq) {
            r.answered = true;
            r.error = rxm[i].m.nack.error;
            r.detail = rxm[i].m.nack.detail;
            answers++;
        }
    }
    CHECK_EQ(answers, 1); /* exactly one answer per command */
    return r;
}

#define CHECK_ACK(r)                       \
    do {                                   \
        reply r_ = (r);                    \
        CHECK(r_.answered && r_.ack);      \
        if (!r_.ack)                       \
            fprintf(stderr, "  NACK error %u detail %u\n", r_.error, r_.detail); \
    } while (0)
#define CHECK_NACK(r, err, det)             \
    do {                                    \
        reply r_ = (r);                     \
        CHECK(r_.answered && !r_.ack);      \
        CHECK_EQ(r_.error, (err));          \
        CHECK_EQ(r_.detail, (det));         \
    } while (0)

static void hello(uint8_t version, uint32_t hash)
{
    proto_msg_t m;
    m.hello_req.proto_version = version;
    m.hello_req.catalogue_hash = hash;
    send_msg(PROTO_ID_HELLO_REQ, &m);
    (void)hp_time_advance(100);
    poll_once();
}

static void open_session(void)
{
    size_t from = rxn;
    hello(PROTO_VERSION, PROTO_CATALOGUE_HASH);
    const rx_msg *h = last_id(PROTO_ID_HELLO);
    CHECK(h != NULL && (size_t)(h - rxm) >= from);
    CHECK(h && h->m.hello.session_open == 1);
}

static void set_outputs(uint8_t mask, const uint16_t v[8])
{
    proto_msg_t m;
    m.set_outputs.mask = mask;
    memcpy(m.set_outputs.pulse_us, v, sizeof m.set_outputs.pulse_us);
    send_msg(PROTO_ID_SET_OUTPUTS, &m);
}

static const uint16_t motors_off[8] = {1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500};

static reply arm(uint32_t magic)
{
    proto_msg_t m;
    m.arm.magic = magic;
    return command(PROTO_ID_ARM, &m);
}

static void arm_now(void)
{
    set_outputs(0xFF, motors_off);
    (void)hp_time_advance(100);
    poll_once();
    CHECK_ACK(arm(PROTO_ARM_MAGIC));
}

static proto_status_t status_now(void)
{
    size_t from = rxn;
    run_ms(101);
    const rx_msg *s = last_id(PROTO_ID_STATUS);
    CHECK(s != NULL && (size_t)(s - rxm) >= from);
    proto_status_t z;
    memset(&z, 0, sizeof z);
    return s ? s->m.status : z;
}

/* ---- tests ----------------------------------------------------------------------- */

static void test_boot(void)
{
    boot();
    CHECK_EQ(rxn, 1);
    CHECK_EQ(rxm[0].id, PROTO_ID_HELLO);
    const proto_hello_t *h = &rxm[0].m.hello;
    CHECK_EQ(h->session_open, 0);
    CHECK_EQ(h->proto_version, PROTO_VERSION);
    CHECK_EQ(h->catalogue_hash, PROTO_CATALOGUE_HASH);
    CHECK_EQ(h->board_id, 0x0405);
    CHECK_EQ(h->platform, PROTO_PLATFORM_HOST_EMULATOR);
    CHECK_EQ(h->reset_cause, PROTO_RESET_CAUSE_POWER_ON);
    CHECK_EQ(h->image_state, PROTO_IMAGE_UNCHECKED); /* erased flash: no header */
    CHECK_EQ(h->fw_major, CFG_FW_VERSION_MAJOR);
    CHECK_EQ(h->fw_minor, CFG_FW_VERSION_MINOR);
    CHECK(h->capabilities & (1u << PROTO_CAPABILITY_WATCHDOG));
    CHECK(h->capabilities & (1u << PROTO_CAPABILITY_IMU_BATCH));
    /* boot outputs: motors at their disarmed value, servos neutral */
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(1), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
    CHECK_EQ(hp_pwm_pulse(7), 1500);
    CHECK(hp_watchdog_running());
    CHECK_EQ(hp_watchdog_timeout_ms(), CFG_WDG_TIMEOUT_MS);
    proto_status_t s = status_now();
    CHECK_EQ(s.arm_state, 0);
    CHECK_EQ(s.output_source, PROTO_OUTPUT_SOURCE_DISARMED);
    CHECK_EQ(s.sensors_healthy & 1u, 0); /* no IMU on the bus */
    CHECK_EQ(s.flags & 0x08u, 0x08u);    /* watchdog armed */
    CHECK_EQ(s.flags & 0x02u, 0);        /* no session */
    /* a port's notice reaches the host as TEXT, with its severity */
    size_t from = rxn;
    app_notice(PROTO_SEVERITY_WARNING, "clock: HSI fallback");
    drain();
    const rx_msg *n = last_id(PROTO_ID_TEXT);
    CHECK(n && (size_t)(n - rxm) >= from && n->m.text.severity == PROTO_SEVERITY_WARNING);
    CHECK(text_seen("clock: HSI fallback", from));
}

static void test_handshake(void)
{
    boot();
    size_t from = rxn;
    hello(PROTO_VERSION, PROTO_CATALOGUE_HASH ^ 1u);
    const rx_msg *h = last_id(PROTO_ID_HELLO);
    CHECK(h && (size_t)(h - rxm) >= from && h->m.hello.session_open == 0);
    CHECK(h && h->m.hello.catalogue_hash == PROTO_CATALOGUE_HASH);
    CHECK(text_seen("catalogue mismatch", from));
    /* both hashes are named */
    char want[16];
    snprintf(want, sizeof want, "0x%08x", PROTO_CATALOGUE_HASH ^ 1u);
    CHECK(text_seen(want, from));
    snprintf(want, sizeof want, "0x%08x", PROTO_CATALOGUE_HASH);
    CHECK(text_seen(want, from));
    /* no session: commands refused, except DISARM, TIMESYNC_REQ and REBOOT */
    proto_msg_t m;
    m.config_failsafe.hold_ms = 50;
    m.config_failsafe.failsafe_ms = 200;
    CHECK_NACK(command(PROTO_ID_CONFIG_FAILSAFE, &m), PROTO_NACK_NO_SESSION, 0);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_NO_SESSION, 0);
    CHECK_ACK(command(PROTO_ID_DISARM, &m));
    /* wrong version, right hash: no session either */
    hello(2, PROTO_CATALOGUE_HASH);
    CHECK(last_id(PROTO_ID_HELLO)->m.hello.session_open == 0);
    open_session();
    CHECK_ACK(command(PROTO_ID_CONFIG_FAILSAFE, &m));
    proto_status_t s = status_now();
    CHECK_EQ(s.flags & 0x02u, 0x02u);
    /* SET_OUTPUTS without a session is ignored and counted */
    boot();
    uint16_t v[8] = {1000, 1000, 1700, 1700, 1700, 1700, 1700, 1700};
    set_outputs(0xFC, v);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
    s = status_now();
    CHECK_EQ(s.outputs_rejected, 6);
}

static void test_timesync(void)
{
    boot();
    proto_msg_t m;
    m.timesync_req.host_time_ns = 0x1122334455667788ull;
    send_msg(PROTO_ID_TIMESYNC_REQ, &m);
    (void)hp_time_advance(250);
    uint64_t t_rx = hp_time_now();
    poll_once();
    const rx_msg *r = last_id(PROTO_ID_TIMESYNC);
    CHECK(r != NULL);
    CHECK(r && r->m.timesync.host_time_ns == 0x1122334455667788ull);
    CHECK(r && r->m.timesync.board_time_us == t_rx);
}

static void test_every_nack(void)
{
    boot();
    open_session();
    proto_msg_t m;
    /* UNKNOWN_MESSAGE: an id the catalogue lacks */
    size_t from = rxn;
    uint8_t seq = send(0x7F, (const uint8_t *)"\x01\x02", 2);
    run_ms(1);
    const rx_msg *n = last_id(PROTO_ID_NACK);
    CHECK(n && (size_t)(n - rxm) >= from);
    CHECK(n && n->m.nack.msg_id == 0x7F && n->m.nack.seq == seq);
    CHECK(n && n->m.nack.error == PROTO_NACK_UNKNOWN_MESSAGE);
    /* BAD_LENGTH: ARM with 3 bytes */
    from = rxn;
    seq = send(PROTO_ID_ARM, (const uint8_t *)"ARM", 3);
    run_ms(1);
    n = last_id(PROTO_ID_NACK);
    CHECK(n && (size_t)(n - rxm) >= from);
    CHECK(n && n->m.nack.msg_id == PROTO_ID_ARM && n->m.nack.seq == seq);
    CHECK(n && n->m.nack.error == PROTO_NACK_BAD_LENGTH);
    /* UNSUPPORTED: a board-to-host message sent to the board */
    memset(&m, 0, sizeof m);
    CHECK_NACK(command(PROTO_ID_STATUS, &m), PROTO_NACK_UNSUPPORTED, 0);
    /* BAD_MAGIC */
    CHECK_NACK(arm(0x214D5240u), PROTO_NACK_BAD_MAGIC, 0);
    m.reboot.mode = 0;
    m.reboot.magic = 0x544F4F43u;
    CHECK_NACK(command(PROTO_ID_REBOOT, &m), PROTO_NACK_BAD_MAGIC, 1);
    /* OUT_OF_RANGE with the field index */
    m.config_outputs = (proto_config_outputs_t){.channel = 3, .kind = 0, .min_us = 1000, .max_us = 2000,
                                                .neutral_us = 1500, .failsafe_us = 1500,
                                                .disarmed_us = 2100, .rate_group = 0};
    CHECK_NACK(command(PROTO_ID_CONFIG_OUTPUTS, &m), PROTO_NACK_OUT_OF_RANGE, 6);
    m.config_outputs.disarmed_us = 1500;
    m.config_outputs.channel = 9;
    CHECK_NACK(command(PROTO_ID_CONFIG_OUTPUTS, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.config_output_rate.group = 0;
    m.config_output_rate.rate_hz = 400; /* servos in group 0 */
    CHECK_NACK(command(PROTO_ID_CONFIG_OUTPUT_RATE, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.config_streams.msg_id = PROTO_ID_ARM;
    m.config_streams.rate_hz = 10;
    CHECK_NACK(command(PROTO_ID_CONFIG_STREAMS, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.config_failsafe.hold_ms = 300;
    m.config_failsafe.failsafe_ms = 200;
    CHECK_NACK(command(PROTO_ID_CONFIG_FAILSAFE, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.config_rc = (proto_config_rc_t){.protocol = 1, .takeover_channel = 16, .takeover_threshold_us = 1800,
                                      .passthrough = {0, 1, 2, 3, 4, 5, 6, 7}};
    CHECK_NACK(command(PROTO_ID_CONFIG_RC, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.config_rc.takeover_channel = 4;
    m.config_rc.passthrough[5] = 16;
    CHECK_NACK(command(PROTO_ID_CONFIG_RC, &m), PROTO_NACK_OUT_OF_RANGE, 3);
    m.config_loadcell.channel = 2;
    m.config_loadcell.scale = 1.0f;
    CHECK_NACK(command(PROTO_ID_CONFIG_LOADCELL, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.config_loadcell.channel = 1;
    m.config_loadcell.scale = 0.0f;
    CHECK_NACK(command(PROTO_ID_CONFIG_LOADCELL, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.config_rpm.channel = 0;
    m.config_rpm.pulses_per_rev = 0;
    CHECK_NACK(command(PROTO_ID_CONFIG_RPM, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.config_arming.required_sensors = 0x0100;
    CHECK_NACK(command(PROTO_ID_CONFIG_ARMING, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.config_imu.odr_hz = 1234;
    CHECK_NACK(command(PROTO_ID_CONFIG_IMU, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.config_imu.odr_hz = 8000; /* a real ODR, but not served without FIFO reads */
    CHECK_NACK(command(PROTO_ID_CONFIG_IMU, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.tare.mask = 0x04;
    m.tare.samples = 8;
    CHECK_NACK(command(PROTO_ID_TARE, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    m.tare.mask = 0x01;
    m.tare.samples = 0;
    CHECK_NACK(command(PROTO_ID_TARE, &m), PROTO_NACK_OUT_OF_RANGE, 1);
    m.reboot.mode = 2;
    m.reboot.magic = PROTO_REBOOT_MAGIC;
    CHECK_NACK(command(PROTO_ID_REBOOT, &m), PROTO_NACK_OUT_OF_RANGE, 0);
    /* BUSY: a tare still collecting (no HX711 answers, so it never ends) */
    m.tare.mask = 0x01;
    m.tare.samples = 8;
    CHECK_ACK(command(PROTO_ID_TARE, &m));
    CHECK_NACK(command(PROTO_ID_TARE, &m), PROTO_NACK_BUSY, 0);
    /* REFUSED_SAFETY: no IMU on the bus, IMU required by default */
    set_outputs(0xFF, motors_off);
    run_ms(1);
    from = rxn;
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_SENSOR_UNHEALTHY);
    CHECK(text_seen("ARM refused: required sensor unhealthy: IMU (", from));
    /* the default outputs configuration was never changed by the refusals */
    m.config_arming.required_sensors = 0;
    CHECK_ACK(command(PROTO_ID_CONFIG_ARMING, &m));
    uint16_t hot[8] = {1200, 1000, 1500, 1500, 1500, 1500, 1500, 1500};
    set_outputs(0xFF, hot);
    run_ms(1);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_MOTORS_NOT_DISARMED_VALUE);
    /* a silent link: the frame before ARM is older than hold_ms */
    set_outputs(0xFF, motors_off);
    run_ms(1);
    CHECK_ACK(command(PROTO_ID_DISARM, &m));
    run_ms(150); /* HOLD after 100 ms of no SET_OUTPUTS */
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_LINK_UNHEALTHY);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_FAILSAFE_ACTIVE);
    arm_now();
    /* refused while armed */
    m.config_outputs.channel = 2;
    CHECK_NACK(command(PROTO_ID_CONFIG_OUTPUTS, &m), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_ARMED);
    m.reboot.mode = 0;
    m.reboot.magic = PROTO_REBOOT_MAGIC;
    CHECK_NACK(command(PROTO_ID_REBOOT, &m), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_ARMED);
    m.tare.mask = 0x02;
    m.tare.samples = 4;
    CHECK_NACK(command(PROTO_ID_TARE, &m), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_ARMED);
    CHECK(last_run == HP_RUN_RETURNED);
}

static void test_arm_and_failsafe_timeline(void)
{
    boot_with_imu();
    open_session();
    proto_status_t s = status_now();
    CHECK_EQ(s.sensors_healthy & 1u, 1u);
    CHECK_EQ(s.sensors_present & 1u, 1u);
    arm_now();
    size_t from = rxn;
    uint16_t fly[8] = {1600, 1650, 1400, 1500, 1500, 1500, 1500, 1500};
    uint64_t t_last = 0;
    for (int k = 0; k < 20; k++) {
        set_outputs(0xFF, fly);
        (void)hp_time_advance(1000);
        imu_tick();
        t_last = hp_time_now(); /* the pass that decodes it */
        poll_once();
        run_ms(9);
    }
    CHECK(text_seen("armed", from - 3));
    CHECK_EQ(hp_pwm_pulse(0), 1600);
    CHECK_EQ(hp_pwm_pulse(1), 1650);
    CHECK_EQ(hp_pwm_pulse(2), 1400);
    /* now the host goes silent: step to the microsecond */
    run_until(t_last + 99999);
    CHECK_EQ(hp_pwm_pulse(0), 1600);
    (void)hp_time_advance(1);
    poll_once(); /* t_last + 100 ms: HOLD, values kept */
    CHECK_EQ(hp_pwm_pulse(0), 1600);
    s = status_now(); /* 101 ms later */
    CHECK_EQ(s.failsafe, PROTO_FAILSAFE_HOLD);
    CHECK_EQ(s.output_source, PROTO_OUTPUT_SOURCE_HOLD);
    CHECK_EQ(s.arm_state, 1);
    run_until(t_last + 299999);
    CHECK_EQ(hp_pwm_pulse(0), 1600);
    (void)hp_time_advance(1);
    poll_once(); /* t_last + 300 ms exactly */
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(1), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1500); /* servo failsafe value */
    CHECK_EQ(hp_pwm_write_time(0), t_last + 300000);
    CHECK(text_seen("failsafe", from));
    s = status_now();
    CHECK_EQ(s.arm_state, 0);
    CHECK_EQ(s.failsafe, PROTO_FAILSAFE_FAILSAFE);
    CHECK_EQ(s.output_source, PROTO_OUTPUT_SOURCE_FAILSAFE);
    CHECK_EQ(s.failsafe_events, 1);
    /* the host comes back: motors stay disarmed until a new ARM */
    set_outputs(0xFF, fly);
    run_ms(5);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1400);
    s = status_now();
    CHECK_EQ(s.failsafe, PROTO_FAILSAFE_NONE);
    CHECK_EQ(s.arm_state, 0);
    CHECK(s.outputs_rejected >= 2); /* the motor values while disarmed */
    set_outputs(0xFF, fly);
    run_ms(1);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_MOTORS_NOT_DISARMED_VALUE);
    arm_now();
    set_outputs(0xFF, fly);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(0), 1600);
    /* DISARM: motors to their disarmed value in the same pass */
    proto_msg_t m;
    CHECK_ACK(command(PROTO_ID_DISARM, &m));
    CHECK_EQ(hp_pwm_pulse(0), 1000);
}

static void test_clamping(void)
{
    boot_with_imu();
    open_session();
    arm_now();
    proto_status_t s0 = status_now();
    uint16_t wild[8] = {2600, 900, 3000, 100, 1500, 1500, 1500, 1500};
    set_outputs(0x0F, wild);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(0), 2000);
    CHECK_EQ(hp_pwm_pulse(1), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 2000);
    CHECK_EQ(hp_pwm_pulse(3), 1000);
    size_t from = rxn;
    run_ms(25);
    const rx_msg *o = last_id(PROTO_ID_OUTPUTS);
    CHECK(o && (size_t)(o - rxm) >= from);
    CHECK(o && o->m.outputs.clamped_mask == 0x0F);
    CHECK(o && o->m.outputs.pulse_us[0] == 2000 && o->m.outputs.armed == 1);
    CHECK(o && o->m.outputs.source == PROTO_OUTPUT_SOURCE_HOST);
    proto_status_t s = status_now();
    CHECK_EQ(s.outputs_clamped - s0.outputs_clamped, 4);
    /* a narrower channel range from CONFIG_OUTPUTS (while disarmed) */
    proto_msg_t m;
    CHECK_ACK(command(PROTO_ID_DISARM, &m));
    m.config_outputs = (proto_config_outputs_t){.channel = 2, .kind = 0, .min_us = 1200, .max_us = 1800,
                                                .neutral_us = 1450, .failsafe_us = 1300,
                                                .disarmed_us = 1450, .rate_group = 0};
    CHECK_ACK(command(PROTO_ID_CONFIG_OUTPUTS, &m));
    CHECK_EQ(hp_pwm_pulse(2), 1450);
    set_outputs(0x04, wild);
    run_ms(1);
    CHECK_EQ(hp_pwm_pulse(2), 1800);
}

static void test_flood_and_garbage(void)
{
    boot_with_imu();
    open_session();
    proto_status_t s0 = status_now();
    /* a frame of protocol version 2: counted as a CRC error, told once */
    {
        uint8_t raw[8] = {host_seq++, PROTO_ID_DISARM, 0, 0, 0, 0};
        const uint8_t covered[3] = {0x02, raw[0], raw[1]}; /* version byte 2, seq, id */
        uint32_t c = ref_crc32(covered, 3);
        for (int i = 0; i < 4; i++)
            raw[2 + i] = (uint8_t)(c >> (8 * i));
        uint8_t enc[16];
        size_t en = proto_cobs_encode(raw, 6, enc, sizeof enc);
        enc[en++] = 0;
        size_t from_v = rxn;
        send_raw(enc, en);
        send_raw(enc, en);
        run_ms(1);
        CHECK(text_seen("protocol version 2", from_v));
        size_t texts = count_id(PROTO_ID_TEXT, from_v);
        CHECK_EQ(texts, 1);
    }
    /* garbage: random bytes, then a frame must get through within one frame */
    srand(3);
    uint8_t junk[300];
    for (size_t i = 0; i < sizeof junk; i++)
        junk[i] = (uint8_t)(rand() % 255 + 1); /* no delimiter at all: oversize */
    send_raw(junk, sizeof junk);
    send_raw((const uint8_t *)"\x00", 1);
    for (size_t i = 0; i < sizeof junk; i++)
        junk[i] = (uint8_t)rand();
    send_raw(junk, 200);
    send_raw((const uint8_t *)"\x00", 1);
    /* a frame with one flipped bit: CRC */
    uint8_t w[64];
    size_t n = proto_encode_frame(w, sizeof w, host_seq++, PROTO_ID_DISARM, NULL, 0);
    w[3] ^= 0x01;
    send_raw(w, n);
    size_t from = rxn;
    hello(PROTO_VERSION, PROTO_CATALOGUE_HASH);
    /* 520 bytes queued: beyond one pass's budget, so the answer comes in the next */
    CHECK(last_id(PROTO_ID_HELLO) == NULL || (size_t)(last_id(PROTO_ID_HELLO) - rxm) < from);
    run_ms(1);
    CHECK(last_id(PROTO_ID_HELLO) && (size_t)(last_id(PROTO_ID_HELLO) - rxm) >= from);
    proto_status_t s = status_now();
    CHECK(s.decode_errors > s0.decode_errors);
    CHECK(s.crc_errors >= s0.crc_errors + 1);

    /* flood: fill the receive ring with SET_OUTPUTS every pass for 200 ms */
    uint64_t taken0 = hp_stream_rx_taken(HP_STREAM_HOST);
    size_t imu0 = count_id(PROTO_ID_IMU, 0);
    uint64_t max_per_pass = 0;
    uint16_t v[8] = {1000, 1000, 1600, 1500, 1500, 1500, 1500, 1500};
    for (int ms = 0; ms < 200; ms++) {
        uint8_t f[32];
        for (;;) {
            size_t len = proto_encode_frame(f, sizeof f, host_seq, PROTO_ID_SET_OUTPUTS, NULL, 0);
            proto_msg_t m;
            m.set_outputs.mask = 0xFC;
            memcpy(m.set_outputs.pulse_us, v, sizeof v);
            uint8_t p[32];
            size_t pn = proto_pack(PROTO_ID_SET_OUTPUTS, &m, p);
            len = proto_encode_frame(f, sizeof f, host_seq, PROTO_ID_SET_OUTPUTS, p, pn);
            if (hp_stream_rx_pending(HP_STREAM_HOST) + len > HP_RX_RING_HOST) {
                /* one more that does not fit: the port counts an overrun */
                (void)hp_stream_inject(HP_STREAM_HOST, f, len);
                host_seq++;
                break;
            }
            CHECK_EQ(hp_stream_inject(HP_STREAM_HOST, f, len), len);
            host_seq++;
        }
        uint64_t before = hp_stream_rx_taken(HP_STREAM_HOST);
        run_ms(1);
        uint64_t per = hp_stream_rx_taken(HP_STREAM_HOST) - before;
        if (per > max_per_pass)
            max_per_pass = per;
    }
    CHECK(max_per_pass <= CFG_LINK_RX_BUDGET);
    CHECK(hp_stream_rx_taken(HP_STREAM_HOST) - taken0 >= 200u * CFG_LINK_RX_BUDGET - 64u);
    /* the loop was not starved: IMU samples still went out every ms */
    CHECK(count_id(PROTO_ID_IMU, 0) - imu0 >= 195);
    CHECK_EQ(hp_pwm_pulse(2), 1600);
    s = status_now();
    CHECK(s.rx_overruns > 0);
    CHECK(s.seq_gaps > 0); /* frames cut by the overruns */
    CHECK(last_run == HP_RUN_RETURNED);
}

/* S.BUS frame: 16 channels of 11 bits LSB first. us = 880 + count * 5 / 8. */
static void sbus_send(const uint16_t us[16], uint8_t flags)
{
    uint8_t f[25];
    memset(f, 0, sizeof f);
    f[0] = 0x0F;
    unsigned bit = 0;
    for (int ch = 0; ch < 16; ch++) {
        unsigned count = ((unsigned)us[ch] - 880u) * 8u / 5u;
        for (int b = 0; b < 11; b++, bit++) {
            if (count & (1u << b))
                f[1 + bit / 8] |= (uint8_t)(1u << (bit % 8));
        }
    }
    f[23] = flags;
    f[24] = 0x00;
    CHECK_EQ(hp_stream_inject(HP_STREAM_RC, f, sizeof f), sizeof f);
}

static void test_takeover(void)
{
    boot_with_imu();
    open_session();
    proto_msg_t m;
    m.config_rc = (proto_config_rc_t){.protocol = 1, .takeover_channel = 4, .takeover_threshold_us = 1800,
                                      .passthrough = {2, 2, 0, 1, 0xFF, 0xFF, 0xFF, 0xFF}};
    CHECK_ACK(command(PROTO_ID_CONFIG_RC, &m));
    uint16_t rc[16];
    for (int i = 0; i < 16; i++)
        rc[i] = 1500;
    rc[0] = 1300;
    rc[1] = 1700;
    rc[2] = 1800; /* the pilot's throttle */
    rc[4] = 2000; /* switch: pilot */
    memcpy(rcx.us, rc, sizeof rc);
    rcx.on = true;
    run_ms(3);
    /* takeover with no flight since boot: servos follow the pilot, motors stay off */
    CHECK_EQ(hp_pwm_pulse(2), 1300);
    CHECK_EQ(hp_pwm_pulse(3), 1700);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_PILOT_TAKEOVER);
    /* switch back, arm, fly; then the pilot takes over: motors follow the pilot */
    rcx.us[4] = 1000;
    run_ms(15);
    arm_now();
    uint16_t fly[8] = {1550, 1550, 1600, 1400, 1500, 1500, 1500, 1500};
    set_outputs(0xFF, fly);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(0), 1550);
    rcx.us[4] = 1900;
    run_ms(15);
    CHECK_EQ(hp_pwm_pulse(0), 1800);
    CHECK_EQ(hp_pwm_pulse(1), 1800);
    CHECK_EQ(hp_pwm_pulse(2), 1300);
    CHECK_EQ(hp_pwm_pulse(4), 1500); /* 0xFF: neutral */
    /* whatever the host sends */
    proto_status_t s0 = status_now();
    set_outputs(0xFF, fly);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(0), 1800);
    proto_status_t s = status_now();
    CHECK_EQ(s.outputs_rejected - s0.outputs_rejected, 8);
    CHECK_EQ(s.output_source, PROTO_OUTPUT_SOURCE_PILOT);
    CHECK_EQ(s.flags & 0x04u, 0x04u);
    const rx_msg *r = last_id(PROTO_ID_RC_INPUT);
    CHECK(r && r->m.rc_input.takeover == 1 && r->m.rc_input.channels[4] >= 1895);
    /* the host link was lost during the takeover: the board disarmed, but the
     * pilot keeps the motors (the flight is still on) */
    run_ms(300);
    s = status_now();
    CHECK_EQ(s.arm_state, 0);
    CHECK_EQ(s.failsafe, PROTO_FAILSAFE_FAILSAFE);
    CHECK_EQ(hp_pwm_pulse(0), 1800);
    /* the receiver reports failsafe: takeover ends, the board's failsafe applies */
    rcx.flags = 0x08;
    run_ms(15);
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK_EQ(hp_pwm_pulse(2), 1500);
}

static void test_reboot(void)
{
    boot();
    open_session();
    proto_msg_t m;
    m.reboot.mode = PROTO_REBOOT_MODE_NORMAL;
    m.reboot.magic = PROTO_REBOOT_MAGIC;
    /* the ACK must be out before the reset: do not drain in this pass */
    uint8_t seq = send_msg(PROTO_ID_REBOOT, &m);
    (void)hp_time_advance(100);
    CHECK_EQ(hp_run0(app_poll), HP_RUN_RETURNED);
    CHECK(hp_stream_tx_pending(HP_STREAM_HOST) > 0);
    /* while the ACK is still queued, the board waits */
    (void)hp_time_advance(5000);
    CHECK_EQ(hp_run0(app_poll), HP_RUN_RETURNED);
    size_t from = rxn;
    drain();
    bool acked = false;
    for (size_t i = from; i < rxn; i++)
        acked |= rxm[i].id == PROTO_ID_ACK && rxm[i].m.ack.seq == seq && rxm[i].m.ack.msg_id == PROTO_ID_REBOOT;
    CHECK(acked);
    /* drained: another command gets BUSY meanwhile, then the reset comes after the grace */
    CHECK_EQ(hp_run0(app_poll), HP_RUN_RETURNED);
    CHECK_NACK(command(PROTO_ID_CONFIG_ARMING, &m), PROTO_NACK_BUSY, 0);
    (void)hp_time_advance(CFG_REBOOT_GRACE_US);
    CHECK_EQ(hp_run0(app_poll), HP_RUN_REBOOT);
    CHECK(hp_events() & HP_EVT_REBOOT);

    /* to the bootloader */
    boot();
    open_session();
    m.reboot.mode = PROTO_REBOOT_MODE_BOOTLOADER;
    CHECK_ACK(command(PROTO_ID_REBOOT, &m));
    run_ms(3);
    CHECK_EQ(last_run, HP_RUN_BOOTLOADER);

    /* without a session (a host of another catalogue): still reachable,
     * still guarded by its magic */
    boot();
    hello(PROTO_VERSION, PROTO_CATALOGUE_HASH ^ 1u);
    CHECK(last_id(PROTO_ID_HELLO)->m.hello.session_open == 0);
    m.reboot.mode = PROTO_REBOOT_MODE_BOOTLOADER;
    m.reboot.magic = PROTO_REBOOT_MAGIC ^ 1u;
    CHECK_NACK(command(PROTO_ID_REBOOT, &m), PROTO_NACK_BAD_MAGIC, 1);
    m.reboot.magic = PROTO_REBOOT_MAGIC;
    CHECK_ACK(command(PROTO_ID_REBOOT, &m));
    run_ms(3);
    CHECK_EQ(last_run, HP_RUN_BOOTLOADER);
}

static void test_watchdog(void)
{
    /* a loop that stops being called: the watchdog expires after 50 ms */
    boot();
    run_ms(1);
    CHECK_EQ(hp_time_advance(CFG_WDG_TIMEOUT_MS * 1000u) & HP_EVT_WATCHDOG, 0);
    poll_once(); /* a pass at exactly the deadline still kicks */
    CHECK_EQ(hp_events() & HP_EVT_WATCHDOG, 0);
    CHECK((hp_time_advance(CFG_WDG_TIMEOUT_MS * 1000u + 1u) & HP_EVT_WATCHDOG) != 0);

    /* a healthy loop never lets it expire */
    boot_with_imu();
    for (int i = 0; i < 2000; i++) {
        (void)hp_time_advance(1000);
        imu_tick();
        poll_once();
        CHECK_EQ(hp_events() & HP_EVT_WATCHDOG, 0);
        if (hp_events())
            break;
    }
    open_session();
    arm_now();
    uint16_t fly[8] = {1700, 1700, 1500, 1500, 1500, 1500, 1500, 1500};
    set_outputs(0xFF, fly);
    run_ms(2);
    CHECK_EQ(hp_pwm_pulse(0), 1700);
    /* the IMU bus hangs: every transfer stretches 30 ms, so no pass is healthy */
    imu.stall_us = 30000;
    bool fired = false;
    for (int i = 0; i < 20 && !fired; i++) {
        (void)hp_time_advance(1000);
        imu_tick();
        (void)hp_run0(app_poll);
        fired = (hp_events() & HP_EVT_WATCHDOG) != 0;
    }
    CHECK(fired);
    /* the reset: outputs stop, app_init starts disarmed */
    imu.stall_us = 0;
    hp_model_reset(HAL_RESET_WATCHDOG);
    CHECK_EQ(hp_pwm_pulse(0), 0);
    rxn = 0;
    proto_rx_init(&host_rx);
    CHECK_EQ(hp_run0(app_init), HP_RUN_RETURNED);
    drain();
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    const rx_msg *h = last_id(PROTO_ID_HELLO);
    CHECK(h && h->m.hello.reset_cause == PROTO_RESET_CAUSE_WATCHDOG);
    CHECK(text_seen("watchdog", 0));
    proto_status_t s = status_now();
    CHECK_EQ(s.arm_state, 0);
    CHECK_EQ(s.reset_cause, PROTO_RESET_CAUSE_WATCHDOG);
}

static void can_send_bytes(const uint8_t *b, size_t n, size_t chunk)
{
    while (n > 0) {
        hal_can_frame f;
        f.id = 0x7A0;
        f.len = (uint8_t)(n < chunk ? n : chunk);
        memcpy(f.data, b, f.len);
        CHECK(hp_can_inject(&f));
        b += f.len;
        n -= f.len;
    }
}

static void test_can(void)
{
    boot_with_imu();
    size_t from = rxn;
    proto_msg_t m;
    m.hello_req.proto_version = PROTO_VERSION;
    m.hello_req.catalogue_hash = PROTO_CATALOGUE_HASH;
    uint8_t p[16], w[32];
    size_t pn = proto_pack(PROTO_ID_HELLO_REQ, &m, p);
    size_t wn = proto_encode_frame(w, sizeof w, can_seq++, PROTO_ID_HELLO_REQ, p, pn);
    /* another id on the bus is ignored */
    hal_can_frame other = {.id = 0x123, .len = 3, .data = {0, 1, 2}};
    CHECK(hp_can_inject(&other));
    can_send_bytes(w, wn, 5);
    size_t can0 = can_frames_out;
    run_ms(5); /* 34 bytes of HELLO: 5 CAN frames through 3 mailboxes */
    CHECK(can_frames_out > can0);
    const rx_msg *h = last_id(PROTO_ID_HELLO);
    CHECK(h && (size_t)(h - rxm) >= from && h->m.hello.session_open == 1 && h->can);
    /* telemetry now flows on CAN too (as much as the bus takes; the rest is
     * dropped and counted, never waited for) */
    size_t can_before = can_frames_out;
    from = rxn;
    run_ms(50);
    CHECK(can_frames_out - can_before >= 100u);
    size_t can_imu = 0, uart_imu = 0;
    for (size_t k = from; k < rxn; k++) {
        if (rxm[k].id == PROTO_ID_IMU) {
            can_imu += rxm[k].can;
            uart_imu += !rxm[k].can;
        }
    }
    CHECK(can_imu >= 10);
    CHECK(uart_imu >= 49);
    /* a lost CAN frame: the delimiter resynchronises, the next command is answered */
    wn = proto_encode_frame(w, sizeof w, can_seq++, PROTO_ID_DISARM, NULL, 0);
    can_send_bytes(w, 4, 8); /* only the first part of the frame */
    wn = proto_encode_frame(w, sizeof w, can_seq++, PROTO_ID_DISARM, NULL, 0);
    can_send_bytes((const uint8_t *)"\x00", 1, 8);
    can_send_bytes(w, wn, 8);
    size_t acks = count_id(PROTO_ID_ACK, 0);
    run_ms(8); /* behind at most 128 bytes of telemetry, 3 CAN frames a pass */
    CHECK_EQ(count_id(PROTO_ID_ACK, 0) - acks, 1);
    proto_status_t s = status_now();
    CHECK(s.sensors_present & 0x80u);
    CHECK(s.decode_errors >= 1 || s.crc_errors >= 1);
}

static void test_sensor_fault_while_armed(void)
{
    boot_with_imu();
    open_session();
    arm_now();
    uint16_t fly[8] = {1700, 1700, 1500, 1500, 1500, 1500, 1500, 1500};
    size_t from = rxn;
    for (int i = 0; i < 5; i++) {
        set_outputs(0xFF, fly);
        run_ms(10);
    }
    CHECK_EQ(hp_pwm_pulse(0), 1700);
    /* the IMU stops: stale after 20 ms; the link is fine */
    imu.drdy = false;
    for (int i = 0; i < 5; i++) {
        set_outputs(0xFF, fly);
        run_ms(10);
    }
    CHECK_EQ(hp_pwm_pulse(0), 1000);
    CHECK(text_seen("IMU: unhealthy", from));
    CHECK(text_seen("while armed", from));
    proto_status_t s = status_now();
    CHECK_EQ(s.arm_state, 0);
    CHECK_EQ(s.sensors_healthy & 1u, 0);
    CHECK_EQ(s.failsafe_events, 1);
    /* a frozen IMU (stuck data) is unhealthy too */
    boot_with_imu();
    open_session();
    imu.frozen = true;
    run_ms(80);
    s = status_now();
    CHECK_EQ(s.sensors_healthy & 1u, 0);
    CHECK_EQ(s.sensors_present & 1u, 1u);
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static uint8_t img[16384];

static void stamp(uint32_t len, uint32_t build)
{
    for (size_t i = 0; i < sizeof img; i++)
        img[i] = (uint8_t)(i * 13u + 5u);
    uint8_t *h = img + 0x200;
    memset(h, 0, 32);
    put32(h, 0x4D494C52u);
    h[4] = 1;
    h[6] = 0x05;
    h[7] = 0x04;
    h[8] = 3;
    h[9] = 1;
    h[10] = 4;
    put32(h + 12, len);
    put32(h + 20, build);
    put32(h + 24, 0x08000000u);
    put32(h + 16, ref_crc32(img, len));
}

static void test_image(void)
{
    stamp(12000, 0xB16B00B5u);
    hp_power_on();
    CHECK(hp_flash_load(img, sizeof img));
    rxn = 0;
    proto_rx_init(&host_rx);
    CHECK_EQ(hp_run0(app_init), HP_RUN_RETURNED);
    drain();
    const rx_msg *h = last_id(PROTO_ID_HELLO);
    CHECK(h && h->m.hello.image_state == PROTO_IMAGE_VALID);
    CHECK(h && h->m.hello.fw_major == 3 && h->m.hello.fw_minor == 1 && h->m.hello.fw_patch == 4);
    CHECK(h && h->m.hello.build_id == 0xB16B00B5u);
    proto_status_t s = status_now();
    CHECK_EQ(s.flags & 1u, 1u);

    /* one byte corrupted: INVALID, the compiled-in version, ARM refused */
    img[7000] ^= 0x40;
    hp_power_on();
    CHECK(hp_flash_load(img, sizeof img));
    rxn = 0;
    proto_rx_init(&host_rx);
    host_seq = 0;
    CHECK_EQ(hp_run0(app_init), HP_RUN_RETURNED);
    drain();
    h = last_id(PROTO_ID_HELLO);
    CHECK(h && h->m.hello.image_state == PROTO_IMAGE_INVALID);
    CHECK(h && h->m.hello.fw_major == CFG_FW_VERSION_MAJOR && h->m.hello.build_id == CFG_BUILD_ID);
    CHECK(text_seen("CRC mismatch", 0));
    open_session();
    proto_msg_t m;
    m.config_arming.required_sensors = 0;
    CHECK_ACK(command(PROTO_ID_CONFIG_ARMING, &m));
    set_outputs(0xFF, motors_off);
    run_ms(1);
    CHECK_NACK(arm(PROTO_ARM_MAGIC), PROTO_NACK_REFUSED_SAFETY, PROTO_REFUSE_IMAGE_INVALID);
    s = status_now();
    CHECK_EQ(s.flags & 1u, 0);
}

static void test_streams(void)
{
    boot_with_imu();
    open_session();
    size_t from = rxn;
    run_ms(1000);
    CHECK(count_id(PROTO_ID_STATUS, from) >= 9 && count_id(PROTO_ID_STATUS, from) <= 11);
    CHECK(count_id(PROTO_ID_IMU, from) >= 995);
    CHECK(count_id(PROTO_ID_OUTPUTS, from) >= 49 && count_id(PROTO_ID_OUTPUTS, from) <= 51);
    /* IMU samples carry the data-ready time */
    const rx_msg *i = last_id(PROTO_ID_IMU);
    CHECK(i && i->m.imu.t_us == (uint32_t)hp_time_now());
    proto_msg_t m;
    m.config_streams.msg_id = PROTO_ID_IMU;
    m.config_streams.rate_hz = 0;
    CHECK_ACK(command(PROTO_ID_CONFIG_STREAMS, &m));
    m.config_streams.msg_id = PROTO_ID_STATUS;
    m.config_streams.rate_hz = 50;
    CHECK_ACK(command(PROTO_ID_CONFIG_STREAMS, &m));
    from = rxn;
    run_ms(1000);
    CHECK_EQ(count_id(PROTO_ID_IMU, from), 0);
    CHECK(count_id(PROTO_ID_STATUS, from) >= 49 && count_id(PROTO_ID_STATUS, from) <= 51);
    /* IMU at 200 Hz */
    m.config_streams.msg_id = PROTO_ID_IMU;
    m.config_streams.rate_hz = 200;
    CHECK_ACK(command(PROTO_ID_CONFIG_STREAMS, &m));
    from = rxn;
    run_ms(1000);
    CHECK(count_id(PROTO_ID_IMU, from) >= 199 && count_id(PROTO_ID_IMU, from) <= 201);
    /* every stream off: only replies; the loop still runs */
    for (uint8_t id = 0x10; id <= 0x19; id++) {
        m.config_streams.msg_id = id;
        m.config_streams.rate_hz = 0;
        CHECK_ACK(command(PROTO_ID_CONFIG_STREAMS, &m));
    }
    from = rxn;
    run_ms(200);
    CHECK_EQ(rxn - from, 0);
}

static void test_load_and_loop_time(void)
{
    /* every IMU transfer takes 200 us of board time: a pass with a sample
     * lasts 200 us, one pass per 1200 us of board time */
    boot_with_imu();
    imu.stall_us = 200;
    run_ms(300);
    proto_status_t s = status_now();
    CHECK_EQ(s.loop_max_us, 200);
    CHECK(s.load_permille >= 160 && s.load_permille <= 172); /* 200 / 1200 = 16.7 % */
    /* idle passes are not load */
    imu.stall_us = 0;
    imu.drdy = false;
    run_ms(300);
    s = status_now();
    CHECK(s.load_permille <= 5);
}

static void test_tx_full(void)
{
    /* nobody drains the UART: telemetry is dropped and counted, never waited for */
    boot_with_imu();
    open_session();
    for (int i = 0; i < 300; i++) {
        (void)hp_time_advance(1000);
        imu_tick();
        CHECK_EQ(hp_run0(app_poll), HP_RUN_RETURNED);
    }
    CHECK(hp_stream_tx_pending(HP_STREAM_HOST) <= HP_TX_RING_HOST);
    /* replies still fit in the reserve */
    proto_msg_t m;
    m.timesync_req.host_time_ns = 42;
    send_msg(PROTO_ID_TIMESYNC_REQ, &m);
    (void)hp_time_advance(1000);
    CHECK_EQ(hp_run0(app_poll), HP_RUN_RETURNED);
    drain();
    const rx_msg *t = last_id(PROTO_ID_TIMESYNC);
    CHECK(t && t->m.timesync.host_time_ns == 42);
    proto_status_t s = status_now();
    CHECK(s.tx_dropped > 100);
    /* the host sees every dropped frame as a sequence gap (mod 256: u8 seq) */
    CHECK(host_rx.counters.seq_gaps > 0);
    CHECK_EQ(host_rx.counters.seq_gaps % 256u, s.tx_dropped % 256u);
}

/* ---- reply priority on a line paced at 921600 baud (issue 12 item 2) --------------- */

/* The host UART sends at its line rate (host_port.h, paced transmission):
 * bytes leave the ring only as fast as 921600 8N1 carries them. */
static void line_paced(void)
{
    const hal_stream *h = hp_stream(HP_STREAM_HOST);
    h->configure(h, 921600u, HAL_PARITY_NONE, 1);
    hp_stream_pace(HP_STREAM_HOST, true);
}

static uint64_t fine_next_ms;
static uint32_t fine_gps_itow;
static bool fine_gps, fine_sonar;

/* Runs us of board time in 100 us steps, a pass and a read of the line in
 * each (a host that reads in time); the sensors tick every 1 ms (IMU, RC),
 * 50 ms (sonar) and 100 ms (a NAV-PVT) when switched on. */
static void run_fine(uint64_t us)
{
    for (uint64_t t = 0; t < us && last_run == HP_RUN_RETURNED; t += 100) {
        (void)hp_time_advance(100);
        uint64_t now = hp_time_now();
        if (now >= fine_next_ms) {
            fine_next_ms = now + 1000;
            imu_tick();
            rc_tick();
            uint64_t ms = now / 1000;
            if (fine_sonar && ms % 50 == 0)
                (void)hp_stream_inject(HP_STREAM_SONAR, (const uint8_t *)"R123\r", 5);
            if (fine_gps && ms % 100 == 0) {
                uint8_t p[92], f[100];
                memset(p, 0, sizeof p);
                fine_gps_itow += 100;
                for (int i = 0; i < 4; i++)
                    p[i] = (uint8_t)(fine_gps_itow >> (8 * i));
                p[4] = 0xEA, p[5] = 0x07, p[6] = 6, p[7] = 1, p[11] = 0x07, p[20] = 3, p[21] = 1;
                size_t n = gps_ubx_frame(1, 7, p, 92, f, sizeof f);
                (void)hp_stream_inject(HP_STREAM_GPS, f, n);
            }
        }
        poll_once();
    }
}

static void streams_at(uint16_t rate)
{
    proto_msg_t m;
    for (uint8_t id = 0x10; id <= 0x19; id++) {
        m.config_streams.msg_id = id;
        m.config_streams.rate_hz = id == PROTO_ID_IMU_BATCH && rate > 0 ? 4000 : rate;
        CHECK_ACK(command(PROTO_ID_CONFIG_STREAMS, &m));
    }
}

/* Sends a command on the paced line and returns the board time from the
 * pass that decoded it to the host's read of its answer (want: ACK for a
 * command, TIMESYNC for TIMESYNC_REQ). */
static uint64_t reply_latency_us(uint8_t id, const proto_msg_t *m)
{
    size_t from = rxn;
    uint8_t seq = send_msg(id, m);
    uint64_t t_pass = hp_time_now() + 100; /* the next step's pass decodes it */
    for (int i = 0; i < 500; i++) {
        run_fine(100);
        for (size_t k = from; k < rxn; k++) {
            bool ack = rxm[k].id == PROTO_ID_ACK && rxm[k].m.ack.msg_id == id && rxm[k].m.ack.seq == seq;
            bool ts = id == PROTO_ID_TIMESYNC_REQ && rxm[k].id == PROTO_ID_TIMESYNC &&
                      rxm[k].m.timesync.host_time_ns == m->timesync_req.host_time_ns;
            if (ack || ts)
                return rxm[k].t_us - t_pass;
        }
    }
    return UINT64_MAX;
}

static int cmp_u64(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

/* Every stream at its maximum rate (far beyond what 921600 baud carries):
 * an ACK or a TIMESYNC waits behind at most CFG_LINK_UART_TLM_QUEUE bytes
 * of telemetry plus itself; telemetry is what is dropped, and counted, and
 * the host's sequence gaps are exactly those drops. */
static void test_reply_latency_under_full_telemetry(void)
{
    boot_with_imu();
    open_session();
    streams_at(1000);
    line_paced();
    fine_next_ms = 0;
    run_fine(300000);
    uint64_t lat[40];
    proto_msg_t m;
    for (int i = 0; i < 40; i++) {
        if (i % 2) {
            m.timesync_req.host_time_ns = 1000u + (uint64_t)i;
            lat[i] = reply_latency_us(PROTO_ID_TIMESYNC_REQ, &m);
        } else {
            m.config_streams.msg_id = PROTO_ID_STATUS;
            m.config_streams.rate_hz = 1000;
            lat[i] = reply_latency_us(PROTO_ID_CONFIG_STREAMS, &m);
        }
        run_fine(300 + 700 * (uint64_t)(i % 5)); /* different phases against the telemetry */
    }
    qsort(lat, 40, sizeof lat[0], cmp_u64);
    printf("  reply latency under full telemetry (board time): median %llu us, max %llu us\n",
           (unsigned long long)lat[20], (unsigned long long)lat[39]);
    /* 160 B of telemetry + the 10-byte ACK at 10.85 us a byte = 1.85 ms, plus
     * the 100 us step at which this host reads */
    CHECK(lat[39] <= 1950);
    link_counters c;
    link_counters_get(&c);
    printf("  telemetry dropped %u, replies dropped %u\n", (unsigned)c.tlm_dropped,
           (unsigned)c.reply_dropped);
    CHECK(c.tlm_dropped > 500);
    CHECK_EQ(c.reply_dropped, 0);
    CHECK_EQ(hp_stream_line_lost(HP_STREAM_HOST), 0);
    /* streams off, the line drains; one more reply shows every gap */
    for (uint8_t id = 0x10; id <= 0x19; id++) {
        m.config_streams.msg_id = id;
        m.config_streams.rate_hz = 0;
        CHECK(reply_latency_us(PROTO_ID_CONFIG_STREAMS, &m) <= 1950);
    }
    run_fine(50000);
    m.timesync_req.host_time_ns = 7;
    CHECK(reply_latency_us(PROTO_ID_TIMESYNC_REQ, &m) <= 400); /* idle line: its own 24 B */
    link_counters_get(&c);
    CHECK_EQ(host_rx.counters.seq_gaps % 256u, c.tx_dropped % 256u);
}

/* The catalogue's rates with every sensor talking (IMU 1 kHz, GPS 10 Hz,
 * sonar 20 Hz, S.BUS, and the periodic streams, all due together every
 * 100 ms): on a host that reads in time nothing is dropped. */
static void test_nominal_rates_no_drops(void)
{
    boot_with_imu();
    open_session();
    line_paced();
    rcx.on = true;
    for (int i = 0; i < 16; i++)
        rcx.us[i] = 1500;
    fine_gps = fine_sonar = true;
    fine_gps_itow = 0;
    fine_next_ms = 0;
    run_fine(200000); /* GPS and sonar become healthy */
    size_t from = rxn;
    uint32_t gaps0 = host_rx.counters.seq_gaps;
    run_fine(2000000);
    fine_gps = fine_sonar = false;
    size_t nimu = count_id(PROTO_ID_IMU, from), gps = count_id(PROTO_ID_GPS, from);
    size_t range = count_id(PROTO_ID_RANGE, from), rc = count_id(PROTO_ID_RC_INPUT, from);
    printf("  nominal rates, 2 s: IMU %zu, GPS %zu, RANGE %zu, RC_INPUT %zu, STATUS %zu\n", nimu, gps,
           range, rc, count_id(PROTO_ID_STATUS, from));
    CHECK(nimu >= 1995);
    CHECK(gps >= 19);
    CHECK(range >= 39);
    CHECK(rc >= 99);
    link_counters c;
    link_counters_get(&c);
    CHECK_EQ(c.tx_dropped, 0);
    CHECK_EQ(host_rx.counters.seq_gaps - gaps0, 0);
    CHECK_EQ(hp_stream_line_lost(HP_STREAM_HOST), 0);
}

/* REBOOT while every stream runs at its maximum: the ACK is on the host's
 * side of the line before the reset, and the reset follows within the
 * telemetry bound, the TEXT and the ACK, plus the grace for the last byte. */
static void test_reboot_ack_before_reset_under_load(void)
{
    for (int mode = 0; mode < 2; mode++) {
        boot_with_imu();
        open_session();
        streams_at(1000);
        line_paced();
        fine_next_ms = 0;
        run_fine(100000);
        proto_msg_t m;
        m.reboot.mode = mode ? PROTO_REBOOT_MODE_BOOTLOADER : PROTO_REBOOT_MODE_NORMAL;
        m.reboot.magic = PROTO_REBOOT_MAGIC;
        size_t from = rxn;
        uint8_t seq = send_msg(PROTO_ID_REBOOT, &m);
        uint64_t t_pass = hp_time_now() + 100;
        hp_run_result r = HP_RUN_RETURNED;
        size_t seen_before_reset = 0;
        for (int i = 0; i < 1000 && r == HP_RUN_RETURNED; i++) {
            seen_before_reset = rxn;
            (void)hp_time_advance(100);
            r = hp_run0(app_poll);
            if (r == HP_RUN_RETURNED)
                drain();
        }
        CHECK_EQ(r, mode ? HP_RUN_BOOTLOADER : HP_RUN_REBOOT);
        uint64_t t_reset = hp_time_now();
        bool acked = false;
        for (size_t k = from; k < seen_before_reset; k++)
            acked |= rxm[k].id == PROTO_ID_ACK && rxm[k].m.ack.msg_id == PROTO_ID_REBOOT && rxm[k].m.ack.seq == seq;
        CHECK(acked);
        /* nothing the board sent is left on the line at the reset */
        CHECK_EQ(hp_stream_tx_pending(HP_STREAM_HOST), 0);
        printf("  REBOOT mode %d under full telemetry: reset %llu us after the pass that took it\n",
               mode, (unsigned long long)(t_reset - t_pass));
        /* 160 B of telemetry, the TEXT (42 B) and the ACK (10 B): 2.3 ms, then the grace */
        CHECK(t_reset - t_pass <= 2400 + CFG_REBOOT_GRACE_US + 200);
        last_run = HP_RUN_RETURNED;
    }
}

static void test_imu_batch_and_forwarding(void)
{
    boot_with_imu();
    open_session();
    proto_msg_t m;
    m.config_imu.odr_hz = 2000;
    CHECK_ACK(command(PROTO_ID_CONFIG_IMU, &m));
    /* 2 kHz data-ready for 200 ms, one pass per sample */
    for (int i = 0; i < 100; i++) { /* the driver reconfigures the chip first */
        (void)hp_time_advance(500);
        imu_tick();
        poll_once();
    }
    size_t from = rxn;
    for (int i = 0; i < 400; i++) {
        (void)hp_time_advance(500);
        imu_tick();
        poll_once();
    }
    CHECK_EQ(count_id(PROTO_ID_IMU, from), 0);
    size_t nb = count_id(PROTO_ID_IMU_BATCH, from);
    CHECK(nb >= 49 && nb <= 50); /* 400 samples / 8 */
    uint32_t prev_t0 = 0;
    unsigned seen = 0, consecutive = 0;
    for (size_t k = from; k < rxn; k++) {
        if (rxm[k].id != PROTO_ID_IMU_BATCH)
            continue;
        const proto_imu_batch_t *b = &rxm[k].m.imu_batch;
        CHECK_EQ(b->dt_us, 500);
        if (seen++ && b->t0_us - prev_t0 == 4000u)
            consecutive++;
        prev_t0 = b->t0_us;
    }
    CHECK_EQ(consecutive + 1, seen);
    /* back to 1 kHz: single IMU messages again */
    m.config_imu.odr_hz = 1000;
    CHECK_ACK(command(PROTO_ID_CONFIG_IMU, &m));
    run_ms(100);
    from = rxn;
    run_ms(100);
    CHECK(count_id(PROTO_ID_IMU, from) >= 99);
    CHECK_EQ(count_id(PROTO_ID_IMU_BATCH, from), 0);

    /* CONFIG_RPM and CONFIG_LOADCELL reach the drivers */
    m.config_rpm.channel = 1;
    m.config_rpm.pulses_per_rev = 4;
    CHECK_ACK(command(PROTO_ID_CONFIG_RPM, &m));
    m.config_loadcell.channel = 0;
    m.config_loadcell.scale = 0.25f;
    CHECK_ACK(command(PROTO_ID_CONFIG_LOADCELL, &m));
    /* 4 pulses per revolution, a pulse every 5 ms: 3000 rpm */
    for (int i = 0; i < 100; i++) {
        (void)hp_edge_push(HAL_EDGES_RPM1, (uint32_t)hp_time_now(), true);
        run_ms(5);
    }
    const rx_msg *r = last_id(PROTO_ID_RPM);
    CHECK(r && r->m.rpm.rpm[1] > 2990.0f && r->m.rpm.rpm[1] < 3010.0f);
    CHECK(r && (r->m.rpm.stale & 2u) == 0);
}

/* Random commands with the right lengths and random field values, mixed
 * with random bytes: every command is answered exactly once, nothing
 * crashes, and no output ever leaves what the safety rules allow. */
static void test_random_commands(void)
{
    boot_with_imu();
    open_session();
    static const uint8_t ids[] = {0x01, 0x06, 0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x26, 0x27,
                                  0x28, 0x29, 0x2A, 0x2B, 0x2C, 0x2D};
    srand(12345);
    unsigned commands = 0, answers = 0;
    for (int k = 0; k < 6000; k++) {
        uint8_t id = ids[rand() % (int)sizeof ids];
        const proto_msg_info_t *info = proto_msg_info(id);
        uint8_t p[PROTO_MAX_PAYLOAD];
        for (unsigned i = 0; i < info->fixed_size; i++)
            p[i] = (uint8_t)rand();
        if (id == PROTO_ID_REBOOT)
            p[1] ^= 0x5A; /* never the reboot magic */
        if (id == PROTO_ID_HELLO_REQ && rand() % 2) {
            p[0] = PROTO_VERSION;
            for (int i = 0; i < 4; i++)
                p[1 + i] = (uint8_t)(PROTO_CATALOGUE_HASH >> (8 * i));
        }
        if (rand() % 8 == 0) {
            uint8_t junk[40];
            size_t n = (size_t)(rand() % 40);
            for (size_t i = 0; i < n; i++)
                junk[i] = (uint8_t)rand();
            send_raw(junk, n);
            send_raw((const uint8_t *)"", 1); /* the sender's resync delimiter */
        }
        rxn = 0; /* a long run: keep only this round's frames */
        size_t from = 0;
        uint8_t seq = send(id, p, info->fixed_size);
        if (info->reply_id == PROTO_ID_ACK)
            commands++;
        run_ms(1 + (unsigned)(rand() % 3));
        for (size_t i = from; i < rxn; i++) {
            if ((rxm[i].id == PROTO_ID_ACK && rxm[i].m.ack.seq == seq && rxm[i].m.ack.msg_id == id) ||
                (rxm[i].id == PROTO_ID_NACK && rxm[i].m.nack.seq == seq && rxm[i].m.nack.msg_id == id))
                answers++;
        }
        for (uint8_t ch = 0; ch < 8; ch++) {
            uint16_t v = hp_pwm_pulse(ch);
            const out_channel_cfg *c = out_channel(ch);
            CHECK(v == 0 || (v >= 500 && v <= 2500));
            if (c->kind == OUT_KIND_DISABLED)
                CHECK_EQ(v, 0);
            else
                CHECK(v >= c->min_us && v <= c->max_us);
            if (c->kind == OUT_KIND_MOTOR && !arm_is_armed())
                CHECK(v == c->disarmed_us || v == c->failsafe_us);
        }
        CHECK_EQ(last_run, HP_RUN_RETURNED);
        if (last_run != HP_RUN_RETURNED)
            break;
    }
    /* junk ended by a delimiter costs no command */
    CHECK_EQ(answers, commands);
}

int main(void)
{
    RUN(test_boot);
    RUN(test_handshake);
    RUN(test_timesync);
    RUN(test_every_nack);
    RUN(test_arm_and_failsafe_timeline);
    RUN(test_clamping);
    RUN(test_flood_and_garbage);
    RUN(test_takeover);
    RUN(test_reboot);
    RUN(test_watchdog);
    RUN(test_can);
    RUN(test_sensor_fault_while_armed);
    RUN(test_image);
    RUN(test_streams);
    RUN(test_tx_full);
    RUN(test_reply_latency_under_full_telemetry);
    RUN(test_nominal_rates_no_drops);
    RUN(test_reboot_ack_before_reset_under_load);
    RUN(test_load_and_loop_time);
    RUN(test_imu_batch_and_forwarding);
    RUN(test_random_commands);
    return core_report("test_core_app");
}
