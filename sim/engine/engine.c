/*
 * The emulator engine: the firmware (app_init/app_poll on the host port)
 * stepped in lockstep with the device models and the physics rig.
 *
 * Each pass of sim_run: advance board time by engine.tick_us, step the
 * physics at engine.physics_us, let every model produce what is due by now
 * (IMU data-ready edges at their exact ODR times, UART bytes at the times
 * their stop bits end, RPM and sonar edges), move host-link bytes through
 * the link faults, then run one app_poll under hp_run0 (so a reboot from
 * inside the firmware comes back here), and act on the watchdog.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "app.h"
#include "hal.h"
#include "host_port.h"
#include "../models/hx711_chip.h"
#include "../models/icm42688.h"
#include "../models/maxsonar.h"
#include "../models/rc_rx.h"
#include "../models/uart_wire.h"
#include "../models/ublox.h"
#include "rng.h"
#include "sim.h"
#include "sim_api.h"
#include "simmath.h"

sim_params g_par;
sim_world g_world;
sim_rig g_rig;

/* ---- parameter table ------------------------------------------------- */

typedef struct {
    const char *name;
    size_t off;
    double def, lo, hi;
    const char *doc;
} param_desc;

static const param_desc k_params[] = {
#define SIM_PARAM_DESC(name, field, def, lo, hi, doc) {name, offsetof(sim_params, field), def, lo, hi, doc},
    SIM_PARAMS(SIM_PARAM_DESC)
#undef SIM_PARAM_DESC
};
#define N_PARAMS ((int)(sizeof k_params / sizeof k_params[0]))

SIM_API int sim_param_count(void) { return N_PARAMS; }
SIM_API const char *sim_param_name(int i) { return i >= 0 && i < N_PARAMS ? k_params[i].name : NULL; }
SIM_API double sim_param_default(int i) { return i >= 0 && i < N_PARAMS ? k_params[i].def : NAN; }
SIM_API double sim_param_min(int i) { return i >= 0 && i < N_PARAMS ? k_params[i].lo : NAN; }
SIM_API double sim_param_max(int i) { return i >= 0 && i < N_PARAMS ? k_params[i].hi : NAN; }
SIM_API const char *sim_param_doc(int i) { return i >= 0 && i < N_PARAMS ? k_params[i].doc : NULL; }

static double *param_ptr(int i) { return (double *)((char *)&g_par + k_params[i].off); }

SIM_API void sim_defaults(void)
{
    for (int i = 0; i < N_PARAMS; i++) {
        *param_ptr(i) = k_params[i].def;
    }
}

static int param_find(const char *name)
{
    for (int i = 0; i < N_PARAMS; i++) {
        if (strcmp(k_params[i].name, name) == 0) {
            return i;
        }
    }
    return -1;
}

SIM_API int sim_param_set(const char *name, double v)
{
    int i = param_find(name);
    if (i < 0) {
        return -1;
    }
    if (!(v >= k_params[i].lo && v <= k_params[i].hi)) {
        return -2;
    }
    *param_ptr(i) = v;
    return 0;
}

SIM_API double sim_param_get(const char *name)
{
    int i = param_find(name);
    return i < 0 ? NAN : *param_ptr(i);
}

/* ---- timestamped byte queues (the host link in both directions) ------ */

#define TQ_SIZE 65536u
typedef struct {
    uint8_t b[TQ_SIZE];
    uint64_t t[TQ_SIZE];
    uint32_t head, tail;
    uint64_t t_last; /* keeps delivery in order under jitter */
    uint32_t dropped;
} tq;

static size_t tq_len(const tq *q) { return (size_t)(q->head - q->tail); }

static void tq_push(tq *q, uint8_t b, uint64_t t)
{
    if (tq_len(q) >= TQ_SIZE) {
        q->dropped++;
        return;
    }
    if (t < q->t_last) {
        t = q->t_last;
    }
    q->t_last = t;
    q->b[q->head % TQ_SIZE] = b;
    q->t[q->head % TQ_SIZE] = t;
    q->head++;
}

/* Bytes due by now, oldest first. The times are in order (tq_push keeps
 * them so), so the due ones are found by bisection and copied in at most
 * two runs, not tested and copied one by one: the host's link_tx drains
 * tens of kB per board second (issue 15: 3.5 % of the run loop). */
static size_t tq_pop_due(tq *q, uint64_t now, uint8_t *dst, size_t max)
{
    size_t len = tq_len(q);
    if (len == 0 || q->t[q->tail % TQ_SIZE] > now) {
        return 0; /* every pass looks at the host's input: mostly none */
    }
    size_t lo = 0, hi = len < max ? len : max; /* count due: in [lo, hi] */
    while (lo < hi) {
        size_t mid = lo + (hi - lo + 1u) / 2u;
        if (q->t[(q->tail + (uint32_t)(mid - 1u)) % TQ_SIZE] <= now) {
            lo = mid;
        } else {
            hi = mid - 1u;
        }
    }
    size_t k = lo;
    size_t at = q->tail % TQ_SIZE;
    size_t first = TQ_SIZE - at < k ? TQ_SIZE - at : k;
    memcpy(dst, q->b + at, first);
    if (k > first) { /* the wrap: rare, and a call even for 0 bytes */
        memcpy(dst + first, q->b, k - first);
    }
    q->tail += (uint32_t)k;
    return k;
}

/* The board -> host queue keeps its times per run of bytes, not per byte
 * (issue 15: stamping every byte's time was the engine's largest single
 * cost). A clean run (no link fault) is bytes sent back to back from the
 * wire time t0_ns at bn ns a byte: byte k ends at ceil((t0_ns + (k + 1) bn)
 * / 1000) us, raised to floor_us (the last time queued before the run, so
 * delivery stays in order): exactly the time tq_push gave it. A faulted
 * byte (latency, corruption) carries its own time: a run with bn == 0
 * whose bytes are all due at floor_us; equal times share a run. */
typedef struct {
    uint64_t t0_ns;
    uint64_t floor_us;
    uint32_t bn; /* ns per byte; 0: every byte at floor_us */
    uint32_t n;  /* bytes in the run */
} rq_run;

typedef struct {
    uint8_t b[TQ_SIZE];
    rq_run run[TQ_SIZE]; /* at most one run per byte */
    uint32_t head, tail;         /* bytes, free-running */
    uint32_t run_head, run_tail; /* runs, free-running */
    uint32_t run_done;           /* bytes of the oldest run already popped */
    uint64_t t_last;
    uint32_t dropped;
} rq;

static size_t rq_len(const rq *q) { return (size_t)(q->head - q->tail); }

static void rq_copy_in(rq *q, const uint8_t *src, size_t n)
{
    size_t at = q->head % TQ_SIZE;
    size_t first = TQ_SIZE - at < n ? TQ_SIZE - at : n;
    memcpy(q->b + at, src, first);
    if (n > first) {
        memcpy(q->b, src + first, n - first);
    }
    q->head += (uint32_t)n;
}

/* The run of the k clean bytes just added at the queue's head. */
static void rq_run_clean(rq *q, size_t k, uint64_t t0_ns, uint64_t bn)
{
    rq_run *r = &q->run[q->run_head % TQ_SIZE];
    r->t0_ns = t0_ns;
    r->floor_us = q->t_last;
    r->bn = (uint32_t)bn;
    r->n = (uint32_t)k;
    q->run_head++;
    uint64_t t = (t0_ns + (uint64_t)k * bn + 999u) / 1000u; /* the last byte's */
    if (t > q->t_last) {
        q->t_last = t;
    }
}

/* m clean bytes, the first ending at ceil((t0_ns + bn) / 1000) us; those
 * the queue cannot hold are dropped and counted (as tq_push did, byte by
 * byte, keeping the first ones). */
static void rq_push_clean(rq *q, const uint8_t *src, size_t m, uint64_t t0_ns, uint64_t bn)
{
    size_t room = TQ_SIZE - rq_len(q);
    size_t k = m < room ? m : room;
    q->dropped += (uint32_t)(m - k);
    if (k == 0) {
        return;
    }
    rq_copy_in(q, src, k);
    rq_run_clean(q, k, t0_ns, bn);
}

/* One byte due at t_us (raised to the last time queued). */
static void rq_push_at(rq *q, uint8_t b, uint64_t t_us)
{
    if (rq_len(q) >= TQ_SIZE) {
        q->dropped++;
        return;
    }
    if (t_us < q->t_last) {
        t_us = q->t_last;
    }
    q->t_last = t_us;
    rq_copy_in(q, &b, 1);
    if (q->run_head != q->run_tail) {
        rq_run *last = &q->run[(q->run_head - 1u) % TQ_SIZE];
        if (last->bn == 0 && last->floor_us == t_us) {
            last->n++;
            return;
        }
    }
    rq_run *r = &q->run[q->run_head % TQ_SIZE];
    r->t0_ns = 0;
    r->floor_us = t_us;
    r->bn = 0;
    r->n = 1;
    q->run_head++;
}

/* Bytes of a run due by now (counted from its first byte). */
static uint32_t rq_run_due(const rq_run *r, uint64_t now)
{
    if (r->floor_us > now) {
        return 0;
    }
    if (r->bn == 0) {
        return r->n;
    }
    uint64_t now_ns = now * 1000u;
    if (now_ns < r->t0_ns) {
        return 0;
    }
    uint64_t k = (now_ns - r->t0_ns) / r->bn; /* ceil(x / 1000) <= now  <=>  x <= now * 1000 */
    return k < r->n ? (uint32_t)k : r->n;
}

/* Bytes due by now, oldest first, at most max. */
static size_t rq_pop_due(rq *q, uint64_t now, uint8_t *dst, size_t max)
{
    size_t k = 0;
    while (k < max && q->run_tail != q->run_head) {
        rq_run *r = &q->run[q->run_tail % TQ_SIZE];
        uint32_t due = rq_run_due(r, now);
        size_t take = due > q->run_done ? due - q->run_done : 0u;
        if (take > max - k) {
            take = max - k;
        }
        size_t at = q->tail % TQ_SIZE;
        size_t first = TQ_SIZE - at < take ? TQ_SIZE - at : take;
        memcpy(dst + k, q->b + at, first);
        if (take > first) {
            memcpy(dst + k + first, q->b, take - first);
        }
        q->tail += (uint32_t)take;
        k += take;
        q->run_done += (uint32_t)take;
        if (q->run_done < r->n) {
            break; /* the rest of this run is not due yet (or max reached) */
        }
        q->run_done = 0;
        q->run_tail++;
    }
    return k;
}

/* ---- engine state ------------------------------------------------------ */

typedef struct {
    bool on;
    double a, b, c, d;
} fault_state;

static struct {
    bool started;
    uint64_t seed;
    int mode;
    uint64_t phys_t_us;
    icm_model icm;
    ublox_model gps;
    maxsonar_model sonar;
    hx711_model hx[2];
    rc_rx_model rc;
    tq host_in;
    rq host_out;
    uint64_t host_in_wire_ns; /* when the host adapter's line is free again */
    uint64_t host_out_wire_ns;
    sim_rng link_rng;
    int burst_left;
    fault_state f[SIM_F_COUNT];
    double lc_drift[2];
    sim_rng lc_rng;
    sim_rng vib_rng;
    uint64_t boots, watchdog_resets, brownouts, reboots, bootloader_entries;
    uint64_t empty_flash_boots; /* resets that found no vector table: the ROM ran */
    uint64_t link_bytes_in, link_bytes_out, link_corrupted, link_dropped;
    uint64_t polls;
    uint64_t idle_skips; /* passes not run: the firmware was waiting (hal_wait_until) */
    uint64_t idle_jumped; /* of those, passes jumped over whole (no model due either) */
    uint64_t rpm_edges[2];
    double rpm_next_angle[2];
    uint16_t pilot_us[RC_RX_CHANNELS];
    int last_reset_cause;
} E;

/* ---- model attachment ---------------------------------------------------- */

static int imu_xfer_cb(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)ctx;
    icm_xfer(&E.icm, hp_time_now(), tx, rx, n);
    return 0;
}

static void hx_write_cb(void *ctx, hal_pin pin, bool high, uint64_t t_us)
{
    (void)pin;
    hx711m_sck((hx711_model *)ctx, t_us, high);
}

static bool hx_read_cb(void *ctx, hal_pin pin, uint64_t t_us)
{
    (void)pin;
    return hx711m_dout((hx711_model *)ctx, t_us);
}

static void edge_cb(void *ctx, uint64_t t_us, bool rising)
{
    hal_edges_id id = (hal_edges_id)(intptr_t)ctx;
    hp_edge_push(id, (uint32_t)t_us, rising);
}

static void attach_models(void)
{
    hp_spi_attach(imu_xfer_cb, NULL);
    hp_gpio_attach(HAL_PIN_HX711_0_SCK, hx_write_cb, NULL, &E.hx[0]);
    hp_gpio_attach(HAL_PIN_HX711_0_DOUT, NULL, hx_read_cb, &E.hx[0]);
    hp_gpio_attach(HAL_PIN_HX711_1_SCK, hx_write_cb, NULL, &E.hx[1]);
    hp_gpio_attach(HAL_PIN_HX711_1_DOUT, NULL, hx_read_cb, &E.hx[1]);
}

/* ---- UART bit-rate mismatch ---------------------------------------------- */

/* Level of bit i of a back-to-back 8N1 stream: start 0, 8 data LSB first, stop 1. */
static int line_bit(const uint8_t *in, size_t i)
{
    size_t pos = i % 10u;
    if (pos == 0) {
        return 0;
    }
    if (pos == 9) {
        return 1;
    }
    return (in[i / 10u] >> (pos - 1u)) & 1;
}

/* Re-samples a back-to-back 8N1 byte stream sent at one bit period by a
 * receiver whose bit period is `ratio` sender bits: the receiver finds each
 * start bit's falling edge, samples the middle of its own bit cells, and
 * keeps the byte whatever the stop bit (the firmware's UART has no
 * framing-error path). Returns the count of bytes the receiver sees. */
static size_t resample_8n1(const uint8_t *in, size_t n, double ratio, uint8_t *out, size_t max)
{
    size_t nbits = n * 10u;
    size_t k = 0;
    size_t i = 0;
    while (i < nbits && k < max) {
        while (i < nbits && line_bit(in, i) == 1) {
            i++; /* idle: hunt for the start bit's falling edge */
        }
        if (i >= nbits) {
            break;
        }
        double t0 = (double)i;
        uint8_t v = 0;
        for (int bit = 0; bit < 8; bit++) {
            size_t si = (size_t)(t0 + ratio * (1.5 + bit));
            int lv = si >= nbits ? 1 : line_bit(in, si);
            v = (uint8_t)(v | (lv << bit));
        }
        out[k++] = v;
        /* ready for the next start bit after the middle of its stop bit */
        i = (size_t)ceil(t0 + ratio * 9.5);
    }
    return k;
}

/* ---- link faults ----------------------------------------------------------- */

#define DIR_RX 1 /* host -> board */
#define DIR_TX 2 /* board -> host */

/* One 8N1 byte's time on the host line. Kept for the last baud seen: a
 * floating division per pass showed in profiles (issue 15), and the value
 * is the same expression's. */
static uint64_t link_byte_ns(void)
{
    static double baud;
    static uint64_t ns;
    if (g_par.link_baud != baud) {
        baud = g_par.link_baud;
        ns = (uint64_t)(10.0e9 / baud);
    }
    return ns;
}

static bool fault_dir(int kind, double dirv, int dir)
{
    if (!E.f[kind].on) {
        return false;
    }
    int mask = (int)dirv;
    return (mask == 0 ? 3 : mask) & dir;
}

/* Passes one byte through drop/corrupt faults; emits 0, 1 or 2 bytes. */
static size_t link_fault_byte(uint8_t b, int dir, uint8_t out[2])
{
    if (fault_dir(SIM_F_LINK_DROP, E.f[SIM_F_LINK_DROP].a, dir)) {
        E.link_dropped++;
        return 0;
    }
    const fault_state *c = &E.f[SIM_F_CORRUPT];
    if (fault_dir(SIM_F_CORRUPT, c->d, dir)) {
        int mode = (int)c->b;
        if (mode == 3 && E.burst_left > 0) {
            E.burst_left--;
            E.link_corrupted++;
            out[0] = (uint8_t)sim_rng_u64(&E.link_rng);
            return 1;
        }
        if (sim_rng_uniform(&E.link_rng) < c->a) {
            E.link_corrupted++;
            switch (mode) {
            case 0: /* bit flip */
                out[0] = (uint8_t)(b ^ (1u << (sim_rng_u64(&E.link_rng) % 8u)));
                return 1;
            case 1: /* insertion of a random byte after this one */
                out[0] = b;
                out[1] = (uint8_t)sim_rng_u64(&E.link_rng);
                return 2;
            case 2: /* deletion */
                return 0;
            default: /* burst: this and the next burst_len-1 bytes replaced */
                E.burst_left = (int)(c->c > 1 ? c->c - 1 : 0);
                out[0] = (uint8_t)sim_rng_u64(&E.link_rng);
                return 1;
            }
        }
    }
    out[0] = b;
    return 1;
}

static uint64_t link_latency_us(void)
{
    const fault_state *l = &E.f[SIM_F_LATENCY];
    if (!l->on) {
        return 0;
    }
    double ms = l->a + l->b * sim_rng_uniform(&E.link_rng);
    return ms > 0 ? (uint64_t)(ms * 1000.0) : 0u;
}

SIM_API size_t sim_link_rx(const uint8_t *src, size_t n)
{
    static uint8_t tmp[8192];
    uint64_t now_ns = hp_time_now() * 1000u;
    uint64_t bn = link_byte_ns();
    size_t done = 0;
    while (done < n) {
        size_t chunk = n - done < 4096u ? n - done : 4096u;
        const uint8_t *p = src + done;
        size_t m = chunk;
        if (E.f[SIM_F_BAUD].on && E.f[SIM_F_BAUD].a > 0) {
            /* host bit period = board bit period * ratio -> the board samples at 1/ratio */
            m = resample_8n1(p, chunk, 1.0 / E.f[SIM_F_BAUD].a, tmp, sizeof tmp);
            p = tmp;
        }
        for (size_t i = 0; i < m; i++) {
            uint8_t o[2];
            size_t k = link_fault_byte(p[i], DIR_RX, o);
            if (E.host_in_wire_ns < now_ns) {
                E.host_in_wire_ns = now_ns;
            }
            for (size_t j = 0; j < k; j++) {
                E.host_in_wire_ns += bn;
                tq_push(&E.host_in, o[j], (E.host_in_wire_ns + 999u) / 1000u + link_latency_us());
            }
        }
        E.link_bytes_in += chunk;
        done += chunk;
    }
    return n;
}

SIM_API uint64_t sim_link_rx_done_us(void) { return E.host_in.t_last; }

SIM_API size_t sim_link_tx(uint8_t *dst, size_t max) { return rq_pop_due(&E.host_out, hp_time_now(), dst, max); }

/* The host line's byte time and idle-line window, fixed for a sim_run
 * (set at its start: a floating compare and conversion per pass showed in
 * profiles, issue 15). */
static uint64_t s_pump_bn, s_pump_idle_ns;

static void link_tx_pump(uint64_t now)
{
    static uint8_t buf[4096], rs[8192];
    uint64_t now_ns = now * 1000u;
    uint64_t bn = s_pump_bn;
    if (E.host_out_wire_ns + s_pump_idle_ns < now_ns) {
        E.host_out_wire_ns = now_ns - s_pump_idle_ns; /* idle line */
    }
    if (hp_stream_tx_pending(HP_STREAM_HOST) == 0) {
        /* most passes: nothing to send; what the drain below would leave
         * (the line free since now once a byte time has passed), without
         * its 64-bit division (issue 15) */
        if (now_ns - E.host_out_wire_ns >= bn) {
            E.host_out_wire_ns = now_ns;
        }
        return;
    }
    uint64_t avail = (now_ns - E.host_out_wire_ns) / bn;
    if (avail == 0) {
        return;
    }
    size_t want = avail < sizeof buf ? (size_t)avail : sizeof buf;
    rq *q = &E.host_out;
    if (!E.f[SIM_F_BAUD].on && !E.f[SIM_F_LINK_DROP].on && !E.f[SIM_F_CORRUPT].on &&
        !E.f[SIM_F_LATENCY].on && TQ_SIZE - rq_len(q) >= want) {
        /* clean and room for all: drained straight into the queue's ring
         * (what the copy through buf and rq_push_clean would leave) */
        size_t at = q->head % TQ_SIZE;
        size_t first = TQ_SIZE - at < want ? TQ_SIZE - at : want;
        size_t n = hp_stream_drain(HP_STREAM_HOST, q->b + at, first);
        if (n == first && want > first) {
            n += hp_stream_drain(HP_STREAM_HOST, q->b, want - first);
        }
        if (n == 0) {
            E.host_out_wire_ns = now_ns;
            return;
        }
        uint64_t t0 = E.host_out_wire_ns;
        E.host_out_wire_ns += n * bn;
        q->head += (uint32_t)n;
        rq_run_clean(q, n, t0, bn);
        E.link_bytes_out += n;
        return;
    }
    size_t n = hp_stream_drain(HP_STREAM_HOST, buf, want);
    if (n == 0) {
        E.host_out_wire_ns = now_ns;
        return;
    }
    uint64_t t0 = E.host_out_wire_ns;
    E.host_out_wire_ns += n * bn;
    const uint8_t *p = buf;
    size_t m = n;
    if (E.f[SIM_F_BAUD].on && E.f[SIM_F_BAUD].a > 0) {
        m = resample_8n1(buf, n, E.f[SIM_F_BAUD].a, rs, sizeof rs);
        p = rs;
    }
    bool clean = !E.f[SIM_F_LINK_DROP].on && !E.f[SIM_F_CORRUPT].on && !E.f[SIM_F_LATENCY].on;
    if (clean) {
        /* no fault touches the bytes: one run, its times implicit */
        rq_push_clean(&E.host_out, p, m, t0, bn);
        E.link_bytes_out += n;
        return;
    }
    for (size_t i = 0; i < m; i++) {
        uint8_t o[2];
        size_t k = link_fault_byte(p[i], DIR_TX, o);
        uint64_t t = (t0 + (uint64_t)(i + 1u) * bn + 999u) / 1000u + link_latency_us();
        for (size_t j = 0; j < k; j++) {
            rq_push_at(&E.host_out, o[j], t);
        }
    }
    E.link_bytes_out += n;
}

/* ---- resets ------------------------------------------------------------------ */

static void models_power_on(uint64_t now)
{
    icm_power_on(&E.icm, now);
    ublox_power_on(&E.gps, now);
    maxsonar_power_on(&E.sonar, now);
    hx711m_power_on(&E.hx[0], now);
    hx711m_power_on(&E.hx[1], now);
    rc_rx_power_on(&E.rc, now);
}

/* The Cortex-M4 starts from the vector table at 0x08000000: its first word is
 * the initial stack pointer, its second the reset handler's address (PM0214
 * 2.3.4). It runs nothing when either is erased, or when the handler points at
 * erased flash: 0xFFFF is no Thumb instruction, so the first fetch faults, the
 * HardFault handler (in the same erased code) faults again and the core locks
 * up (PM0214 2.4.1, "Lockup"). Both happen after a power cut while flashing:
 * between a sector erase and the first write, or, for a tool that writes in
 * address order (stm32flash), after the vector blocks but before the code
 * (and the image header at 0x200, which lies between them: an erased header
 * over running code is therefore only ever an unstamped build). The F405 has
 * no empty-flash check and stays locked until it is reset with BOOT0 held high
 * (README, flashing, Recovery). The emulator plays that user and comes up in
 * its ROM bootloader, counted apart (empty_flash_boots), so the re-flash after
 * such a power cut can be tested without a BOOT0 pin on a pty. */
#define FLASH_BASE_ADDR 0x08000000u

static uint32_t flash_word(const uint8_t *f, uint32_t off)
{
    return (uint32_t)f[off] | ((uint32_t)f[off + 1u] << 8) | ((uint32_t)f[off + 2u] << 16) |
           ((uint32_t)f[off + 3u] << 24);
}

static bool flash_starts(void)
{
    const uint8_t *f = hp_flash();
    uint32_t sp = flash_word(f, 0);
    uint32_t reset = flash_word(f, 4) & ~1u; /* bit 0 is the Thumb bit */
    if (sp == 0xFFFFFFFFu || reset < FLASH_BASE_ADDR ||
        reset - FLASH_BASE_ADDR > HP_FLASH_SIZE - 2u) {
        return false;
    }
    uint32_t off = reset - FLASH_BASE_ADDR;
    return (f[off] & f[off + 1u]) != 0xFFu;
}

static void boot_firmware(void)
{
    E.mode = SIM_MODE_FIRMWARE;
    E.f[SIM_F_LOOP_HANG].on = false; /* a hang ends with the reset */
    E.boots++;
    if (!flash_starts()) {
        E.empty_flash_boots++;
        E.bootloader_entries++;
        E.mode = SIM_MODE_BOOTLOADER;
        return;
    }
    hp_run_result r = hp_run0(app_init);
    if (r != HP_RUN_RETURNED) {
        E.mode = r == HP_RUN_BOOTLOADER ? SIM_MODE_BOOTLOADER : SIM_MODE_FIRMWARE;
    }
}

static void do_reset(hal_reset_cause cause)
{
    hp_model_reset(cause);
    E.last_reset_cause = (int)cause;
    if (cause == HAL_RESET_BROWNOUT || cause == HAL_RESET_POWER_ON) {
        models_power_on(hp_time_now());
    }
    boot_firmware();
}

SIM_API void sim_reset(int cause)
{
    if (!E.started) {
        return;
    }
    do_reset((hal_reset_cause)cause);
}

/* ---- start -------------------------------------------------------------------- */

static double g_rpm_total[2]; /* accumulated rotor angle, rad, for the tachometer edges */

static bool loadcells_present(void)
{
    return g_par.s_lc < 0 ? g_rig == SIM_RIG_STAND : g_par.s_lc > 0.5;
}

SIM_API int sim_start(int rig, uint64_t seed)
{
    if (rig < 0 || rig > 2) {
        return -1;
    }
    g_rig = (sim_rig)rig;
    memset(&E, 0, sizeof E);
    E.seed = seed;
    hp_power_on();
    hp_set_board_serial((uint32_t)(0x52000000u | (seed & 0xFFFFFFu)));
    physics_reset(&g_world, &g_par, g_rig);
    icm_init(&E.icm, seed, g_par.n_accel, g_par.n_gyro, g_par.n_abias, g_par.n_gbias);
    E.icm.absent = g_par.s_imu < 0.5;
    ublox_init(&E.gps, seed, g_par.n_gpsh, g_par.n_gpsv, g_par.n_gpsvel);
    E.gps.silent = g_par.s_gps < 0.5;
    E.gps.power_on_baud = (uint32_t)g_par.gps_baud;
    E.gps.nmea_only = g_par.gps_nmea_only > 0.5;
    ublox_power_on(&E.gps, 0);
    maxsonar_init(&E.sonar, seed, g_par.n_sonar, g_par.s_sonar > 0.5);
    hx711m_init(&E.hx[0], seed, 0, loadcells_present(), g_par.lc0_noise);
    hx711m_init(&E.hx[1], seed, 1, loadcells_present(), g_par.lc1_noise);
    rc_rx_init(&E.rc, (rc_rx_protocol)(int)g_par.rc_proto);
    for (unsigned i = 0; i < RC_RX_CHANNELS; i++) {
        E.pilot_us[i] = E.rc.channels_us[i];
    }
    sim_rng_seed(&E.link_rng, seed, 0x11Bu);
    sim_rng_seed(&E.vib_rng, seed, 0x71Bu);
    attach_models();
    g_rpm_total[0] = g_rpm_total[1] = 0.0;
    E.rpm_next_angle[0] = SIM_PI / g_par.up_ppr;
    E.rpm_next_angle[1] = SIM_PI / g_par.lo_ppr;
    E.started = true;
    E.mode = -1; /* booted by the first sim_run, after the caller loaded the flash */
    E.last_reset_cause = HAL_RESET_POWER_ON;
    return 0;
}

SIM_API int sim_flash_load(const uint8_t *img, size_t n) { return hp_flash_load(img, n) ? 0 : -1; }
SIM_API uint8_t *sim_flash(void) { return hp_flash(); }
SIM_API size_t sim_flash_size(void) { return HP_FLASH_SIZE; }
/* Entries into the ROM bootloader so far (REBOOT to bootloader, or a boot
 * from a flash without vectors): the ROM model starts afresh, at its
 * autobaud, whenever this changes (any reset in between ends its session). */
SIM_API uint64_t sim_rom_entries(void) { return E.bootloader_entries; }

/* ---- the loop -------------------------------------------------------------- */

/* A conversion is due or waits to be read (DOUT low): the driver, which
 * polls the level each pass, would clock it out now. Read-only, so the
 * model's state still changes only when the firmware touches the pins. */
static bool hx711_ready(const hx711_model *m, uint64_t now)
{
    return m->present && !m->powered_down && (!m->dout || m->next_ready_us <= now);
}

static void rpm_edges(int i, double a0, double a1, uint64_t t0_us, double dt_us)
{
    double ppr = i == 0 ? g_par.up_ppr : g_par.lo_ppr;
    double half = SIM_PI / ppr; /* a rising edge every 2 pi / ppr, falling half-way */
    while (E.rpm_next_angle[i] <= a1) {
        double frac = a1 > a0 ? (E.rpm_next_angle[i] - a0) / (a1 - a0) : 1.0;
        if (frac < 0) {
            frac = 0;
        }
        uint64_t t = t0_us + (uint64_t)(frac * dt_us);
        bool rising = (E.rpm_edges[i] & 1u) == 0;
        hp_edge_push(i == 0 ? HAL_EDGES_RPM0 : HAL_EDGES_RPM1, (uint32_t)t, rising);
        E.rpm_edges[i]++;
        E.rpm_next_angle[i] += half;
    }
}

static void physics_tick(uint64_t t_us)
{
    for (uint8_t ch = 0; ch < 8; ch++) {
        g_world.pulse_us[ch] = hp_pwm_pulse(ch);
    }
    double dt = g_par.phys_us * 1e-6;
    double a0[2] = {g_rpm_total[0], g_rpm_total[1]};
    physics_step(&g_world, &g_par, g_rig, dt);
    for (int i = 0; i < 2; i++) {
        if (g_world.rotor[i].present) {
            g_rpm_total[i] += g_world.rotor[i].omega * dt;
            rpm_edges(i, a0[i], g_rpm_total[i], t_us, g_par.phys_us);
        }
    }
    /* load cells: offset + scale * load + drift */
    double ts = (double)t_us * 1e-6;
    E.hx[0].counts = g_par.lc0_off + g_par.lc0_scale * g_world.load[0] + g_par.lc0_drift * ts;
    E.hx[1].counts = g_par.lc1_off + g_par.lc1_scale * g_world.load[1] + g_par.lc1_drift * ts;
    /* battery sense */
    double vpin = g_world.v_batt * 1000.0 / g_par.adc_vgain;
    double ipin = g_par.adc_izero + g_par.adc_imvpa * g_world.i_batt;
    hp_adc_set_mv(HAL_ADC_BATTERY_V, (uint32_t)sim_clamp(vpin, 0, HP_ADC_VREF_MV));
    hp_adc_set_mv(HAL_ADC_BATTERY_I, (uint32_t)sim_clamp(ipin, 0, HP_ADC_VREF_MV));
}

static void gps_position(ublox_truth *t)
{
    double lat0 = g_par.site_lat;
    t->lat_deg = lat0 + g_world.pos[0] / 111319.49;
    t->lon_deg = g_par.site_lon + g_world.pos[1] / (111319.49 * cos(lat0 * SIM_PI / 180.0));
    t->height_m = g_par.site_h - g_world.pos[2];
    for (int k = 0; k < 3; k++) {
        t->vel_ned[k] = g_world.vel[k];
    }
}

static void models_tick(uint64_t now)
{
    uint8_t buf[512], rs[1024];
    /* IMU */
    uint64_t te;
    int r;
    double vib = 0.0;
    if (g_par.n_vib > 0) {
        double o = (g_world.rotor[0].omega + g_world.rotor[1].omega) / 1000.0;
        vib = g_par.n_vib * o * o; /* rotor vibration grows with the square of speed */
    }
    double f[3] = {g_world.f_body[0], g_world.f_body[1], g_world.f_body[2]};
    /* Most passes have no sample due. Without vibration the loop below
     * would only find that out; with it, each turn draws from vib_rng
     * first, so it runs as it always did (the draws are in the stream). */
    bool imu_due = E.icm.period_us != 0 && E.icm.next_sample_us != 0 && E.icm.next_sample_us <= now;
    for (; imu_due || vib > 0;) {
        if (vib > 0) {
            for (int k = 0; k < 3; k++) {
                f[k] = g_world.f_body[k] + vib * sim_rng_normal(&E.vib_rng);
            }
        }
        r = icm_tick(&E.icm, now, f, g_world.w, g_par.site_temp + 5.0, &te);
        if (r == 0) {
            break;
        }
        if (r == 1) {
            hp_edge_push(HAL_EDGES_IMU_DRDY, (uint32_t)te, true);
        }
    }
    /* GPS: receiver -> board, then board -> receiver */
    ublox_truth gt;
    memset(&gt, 0, sizeof gt);
    if (E.gps.next_epoch_us <= now) {
        gps_position(&gt); /* the truth is read only when an epoch is emitted */
    }
    ublox_tick(&E.gps, now, &gt);
    uint32_t fw_baud = hp_stream_baud(HP_STREAM_GPS);
    size_t n = uart_wire_due(&E.gps.out, now, buf, sizeof buf);
    if (n) {
        if (E.gps.silent) {
            n = 0;
        } else if (fw_baud != 0 && fw_baud != E.gps.baud) {
            n = resample_8n1(buf, n, (double)E.gps.baud / fw_baud, rs, sizeof rs);
            hp_stream_inject(HP_STREAM_GPS, rs, n);
        } else {
            hp_stream_inject(HP_STREAM_GPS, buf, n);
        }
    }
    n = hp_stream_drain(HP_STREAM_GPS, buf, sizeof buf);
    if (n && !E.gps.silent) {
        if (fw_baud != 0 && fw_baud != E.gps.baud) {
            n = resample_8n1(buf, n, (double)fw_baud / E.gps.baud, rs, sizeof rs);
            ublox_rx(&E.gps, now, rs, n);
        } else {
            ublox_rx(&E.gps, now, buf, n);
        }
    }
    /* sonar */
    /* the range (a rotation on the coaxial rig) only when the model has
     * something due: a pulse to end or a cycle to start */
    if (E.sonar.present && (E.sonar.fall_us ? E.sonar.fall_us <= now : E.sonar.next_cycle_us <= now)) {
        maxsonar_tick(&E.sonar, now, physics_sonar_range(&g_world, &g_par, g_rig), edge_cb,
                      (void *)(intptr_t)HAL_EDGES_SONAR_PW);
    }
    n = uart_wire_due(&E.sonar.out, now, buf, sizeof buf);
    if (n) {
        hp_stream_inject(HP_STREAM_SONAR, buf, n);
    }
    (void)hp_stream_drain(HP_STREAM_SONAR, buf, sizeof buf);
    /* RC receiver */
    rc_rx_tick(&E.rc, now, edge_cb, (void *)(intptr_t)HAL_EDGES_PPM);
    n = uart_wire_due(&E.rc.out, now, buf, sizeof buf);
    if (n && !(E.f[SIM_F_RC_LOSS].on && E.f[SIM_F_RC_LOSS].a < 0.5)) {
        hp_stream_inject(HP_STREAM_RC, buf, n);
    }
    (void)hp_stream_drain(HP_STREAM_RC, buf, sizeof buf);
    /* host link, host -> board */
    n = tq_pop_due(&E.host_in, now, buf, sizeof buf);
    if (n && E.mode != SIM_MODE_BOOTLOADER) {
        hp_stream_inject(HP_STREAM_HOST, buf, n);
    }
}

/* The earliest board time at which a grid pass would see something besides
 * a waiting firmware: a physics step, a model's next sample, epoch, cycle,
 * edge or frame, a byte on a model's wire or on the host's line, a byte in
 * a device's transmit ring, an HX711 conversion. now when one is pending
 * already. */
static uint64_t next_model_event(uint64_t now)
{
    uint64_t t = E.phys_t_us + (uint64_t)g_par.phys_us;
#define EARLIER(x) do { uint64_t x_ = (x); if (x_ < t) t = x_; } while (0)
    if (E.icm.period_us != 0 && E.icm.next_sample_us != 0) {
        EARLIER(E.icm.next_sample_us);
    }
    EARLIER(E.gps.next_epoch_us);
    if (E.sonar.present) {
        EARLIER(E.sonar.fall_us ? E.sonar.fall_us : E.sonar.next_cycle_us);
    }
    if (E.rc.protocol != RC_RX_NONE) {
        EARLIER(E.rc.next_frame_us);
    }
    for (int i = 0; i < 2; i++) {
        if (E.hx[i].present && !E.hx[i].powered_down) {
            EARLIER(E.hx[i].dout ? E.hx[i].next_ready_us : now);
        }
    }
    if (tq_len(&E.host_in) > 0) {
        EARLIER(E.host_in.t[E.host_in.tail % TQ_SIZE]);
    }
    if (uart_wire_pending(&E.gps.out) || uart_wire_pending(&E.sonar.out) ||
        uart_wire_pending(&E.rc.out) || E.gps.pending_baud) {
        EARLIER(now);
    }
    for (int i = 0; i < HP_STREAM_COUNT; i++) {
        /* the host line is pumped on each jumped pass (idle_jump) */
        if (i != HP_STREAM_HOST && hp_stream_tx_pending((hp_stream_id)i) > 0) {
            EARLIER(now);
        }
    }
#undef EARLIER
    return t;
}

/* While the firmware waits and no model has anything due, the grid passes
 * up to the next event would each do nothing but note an empty line: they
 * are jumped over at once, leaving the state those passes would have left
 * (the idle host line's and models' wires' "free since" times). Returns
 * true if it jumped (the caller's loop goes on from the new time). */
/* Passes from next (a grid point) to the first at or after t: a few at
 * most (every model event lies within a physics step), so counted rather
 * than divided (a 64-bit division per pass showed in profiles, issue 15). */
static uint64_t ticks_until(uint64_t next, uint64_t t, uint64_t tick)
{
    if (t <= next) {
        return 0;
    }
    uint64_t d = t - next;
    if (d > 8u * tick) {
        return (d + tick - 1u) / tick;
    }
    uint64_t k = 0;
    for (uint64_t c = 0; c < d; c += tick) {
        k++;
    }
    return k;
}

/* last_in_run: the last grid point at or before the run's end. */
static bool idle_jump(uint64_t now, uint64_t next, uint64_t last_in_run, uint64_t tick)
{
    if (E.mode != SIM_MODE_FIRMWARE || E.f[SIM_F_LOOP_HANG].on || !hp_waiting() ||
        (hp_events() & HP_EVT_WATCHDOG)) {
        return false;
    }
    uint64_t ev = next_model_event(now);
    uint64_t wd = hp_wait_deadline();
    if (wd < ev) {
        ev = wd;
    }
    uint64_t busy = ticks_until(next, ev, tick); /* first busy pass: next + busy * tick */
    if (busy == 0 || last_in_run < next) {
        return false;
    }
    uint64_t jumped = busy; /* passes next .. next + (busy - 1) * tick */
    if (next + (busy - 1u) * tick > last_in_run) {
        jumped = (last_in_run - next) / tick + 1u;
    }
    uint64_t last_idle = next + (jumped - 1u) * tick;
    E.idle_skips += jumped;
    E.idle_jumped += jumped;
    (void)hp_time_advance(last_idle - now);
    uint8_t none[1];
    (void)uart_wire_due(&E.gps.out, last_idle, none, 0);
    (void)uart_wire_due(&E.sonar.out, last_idle, none, 0);
    (void)uart_wire_due(&E.rc.out, last_idle, none, 0);
    /* the host line moves on each jumped pass as it did (wire times, the
     * idle-line rule): cheap next to a whole pass */
    if (hp_stream_tx_pending(HP_STREAM_HOST) > 0) {
        for (uint64_t t = next; t < last_idle; t += tick) {
            link_tx_pump(t);
        }
    }
    link_tx_pump(last_idle);
    return true;
}

SIM_API int sim_run(uint64_t n_us)
{
    if (!E.started) {
        return -1;
    }
    if (E.mode < 0) {
        boot_firmware();
    }
    uint64_t end = hp_time_now() + n_us;
    uint64_t tick = (uint64_t)g_par.tick_us;
    uint64_t phys = (uint64_t)g_par.phys_us;
    uint64_t last_in_run = end / tick * tick;
    s_pump_bn = link_byte_ns();
    s_pump_idle_ns = 4u * 1000u * tick;
    /* Passes run on a fixed grid of board time (multiples of tick_us), whatever
     * the caller's chunks and however far hal_delay_us moved the clock inside
     * a pass, so a run is the same for a seed however it is cut into calls. */
    uint64_t next = 0; /* the grid point after now: carried, divided only after a jump */
    for (;;) {
        uint64_t now = hp_time_now();
        if (now >= next && now - next < tick) {
            next += tick;
        } else if (!(now < next && next - now <= tick)) {
            next = (now / tick + 1u) * tick;
        }
        if (idle_jump(now, next, last_in_run, tick)) {
            continue;
        }
        if (next > end) {
            if (now < end) {
                (void)hp_time_advance(end - now); /* an expiry is acted on at the next pass */
            }
            break;
        }
        (void)hp_time_advance(next - now);
        uint32_t ev = hp_events();
        now = hp_time_now();
        while (E.phys_t_us + phys <= now) {
            physics_tick(E.phys_t_us);
            E.phys_t_us += phys;
        }
        models_tick(now);
        if (ev & HP_EVT_WATCHDOG) {
            E.watchdog_resets++;
            do_reset(HAL_RESET_WATCHDOG);
            continue;
        }
        if (E.mode == SIM_MODE_FIRMWARE && !E.f[SIM_F_LOOP_HANG].on) {
            if (hx711_ready(&E.hx[0], now) || hx711_ready(&E.hx[1], now)) {
                hp_wake(); /* DOUT low: the data-ready level the driver polls */
            }
            /* The firmware idles (hal_wait_until) and nothing woke it: this
             * pass would find nothing to do, so it is not run. */
            hp_run_result rr = HP_RUN_RETURNED;
            if (hp_waiting()) {
                E.idle_skips++;
            } else {
                rr = hp_run0(app_poll);
                E.polls++;
            }
            if (rr == HP_RUN_REBOOT) {
                E.reboots++;
                link_tx_pump(hp_time_now());
                do_reset(HAL_RESET_SOFTWARE);
                continue;
            }
            if (rr == HP_RUN_BOOTLOADER) {
                E.bootloader_entries++;
                link_tx_pump(hp_time_now());
                hp_model_reset(HAL_RESET_SOFTWARE);
                E.mode = SIM_MODE_BOOTLOADER;
                continue;
            }
        }
        link_tx_pump(hp_time_now());
        ev = hp_events();
        if ((ev & HP_EVT_WATCHDOG) && E.mode != SIM_MODE_BOOTLOADER) {
            E.watchdog_resets++;
            do_reset(HAL_RESET_WATCHDOG);
        }
    }
    return E.mode == SIM_MODE_FIRMWARE && E.f[SIM_F_LOOP_HANG].on ? SIM_MODE_HUNG : E.mode;
}

SIM_API uint64_t sim_time_us(void) { return hp_time_now(); }
SIM_API int sim_mode(void) { return E.mode < 0 ? SIM_MODE_FIRMWARE : E.mode; }

/* ---- CAN --------------------------------------------------------------------- */

SIM_API int sim_can_rx(uint32_t id, const uint8_t *data, uint8_t len)
{
    hal_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = len > 8 ? 8 : len;
    memcpy(f.data, data, f.len);
    return hp_can_inject(&f) ? 0 : -1;
}

SIM_API int sim_can_tx(uint32_t *id, uint8_t *data, uint8_t *len)
{
    hal_can_frame f;
    if (!hp_can_drain(&f)) {
        return 0;
    }
    *id = f.id;
    *len = f.len;
    memcpy(data, f.data, f.len > 8 ? 8 : f.len);
    return 1;
}

/* ---- faults and pilot ----------------------------------------------------------- */

static void apply_device_faults(void)
{
    E.icm.stuck = E.f[SIM_F_IMU_STUCK].on;
    E.icm.absent = E.f[SIM_F_IMU_ABSENT].on || g_par.s_imu < 0.5;
    E.gps.silent = (E.f[SIM_F_GPS_LOSS].on && E.f[SIM_F_GPS_LOSS].a < 0.5) || g_par.s_gps < 0.5;
    E.gps.no_fix = E.f[SIM_F_GPS_LOSS].on && E.f[SIM_F_GPS_LOSS].a >= 0.5;
    E.gps.glitch_n = E.f[SIM_F_GPS_GLITCH].on ? E.f[SIM_F_GPS_GLITCH].a : 0.0;
    E.gps.glitch_e = E.f[SIM_F_GPS_GLITCH].on ? E.f[SIM_F_GPS_GLITCH].b : 0.0;
    E.gps.bad_checksum = E.f[SIM_F_GPS_GLITCH].on && E.f[SIM_F_GPS_GLITCH].c > 0.5;
    E.sonar.no_echo = E.f[SIM_F_SONAR_NO_ECHO].on;
    for (int i = 0; i < 2; i++) {
        bool on = E.f[SIM_F_HX711_STUCK].on && (int)E.f[SIM_F_HX711_STUCK].a == i;
        E.hx[i].stuck_not_ready = on && E.f[SIM_F_HX711_STUCK].b < 0.5;
        E.hx[i].frozen = on && E.f[SIM_F_HX711_STUCK].b >= 0.5;
        g_world.rotor[i].failed = E.f[SIM_F_ESC_FAILURE].on && (int)E.f[SIM_F_ESC_FAILURE].a == i;
    }
    E.rc.failsafe = E.f[SIM_F_RC_LOSS].on && E.f[SIM_F_RC_LOSS].a >= 0.5;
}

SIM_API void sim_fault(int kind, int on, double a, double b, double c, double d)
{
    if (kind < 0 || kind >= SIM_F_COUNT) {
        return;
    }
    if (kind == SIM_F_BROWNOUT) {
        if (on && E.started) {
            E.brownouts++;
            do_reset(HAL_RESET_BROWNOUT);
        }
        return;
    }
    E.f[kind].on = on != 0;
    E.f[kind].a = a;
    E.f[kind].b = b;
    E.f[kind].c = c;
    E.f[kind].d = d;
    if (kind == SIM_F_CORRUPT) {
        E.burst_left = 0;
    }
    apply_device_faults();
}

SIM_API void sim_clear_faults(void)
{
    for (int k = 0; k < SIM_F_COUNT; k++) {
        E.f[k].on = false;
    }
    apply_device_faults();
}

SIM_API void sim_pilot(const uint16_t *channels_us, int n, int failsafe)
{
    for (int i = 0; i < n && i < (int)RC_RX_CHANNELS; i++) {
        E.rc.channels_us[i] = channels_us[i];
    }
    E.rc.failsafe = failsafe != 0;
}

SIM_API void sim_external_load(double thrust_n, double torque_nm)
{
    g_world.ext_load[0] = thrust_n;
    g_world.ext_load[1] = torque_nm;
}

/* ---- truth and stats ------------------------------------------------------------ */

#define TRUTH_FIELDS(X) \
    X("t_us", (double)hp_time_now()) \
    X("mode", (double)sim_mode()) \
    X("boots", (double)E.boots) \
    X("reset_cause", (double)E.last_reset_cause) \
    X("rotor0.present", (double)g_world.rotor[0].present) \
    X("rotor0.omega", g_world.rotor[0].omega) \
    X("rotor0.throttle", g_world.rotor[0].throttle) \
    X("rotor0.pitch", g_world.rotor[0].pitch) \
    X("rotor0.thrust", g_world.rotor[0].thrust) \
    X("rotor0.torque", g_world.rotor[0].torque) \
    X("rotor0.failed", (double)g_world.rotor[0].failed) \
    X("rotor1.present", (double)g_world.rotor[1].present) \
    X("rotor1.omega", g_world.rotor[1].omega) \
    X("rotor1.throttle", g_world.rotor[1].throttle) \
    X("rotor1.pitch", g_world.rotor[1].pitch) \
    X("rotor1.thrust", g_world.rotor[1].thrust) \
    X("rotor1.torque", g_world.rotor[1].torque) \
    X("rotor1.failed", (double)g_world.rotor[1].failed) \
    X("load0", g_world.load[0]) \
    X("load1", g_world.load[1]) \
    X("load_counts0", E.hx[0].counts) \
    X("load_counts1", E.hx[1].counts) \
    X("pos0", g_world.pos[0]) X("pos1", g_world.pos[1]) X("pos2", g_world.pos[2]) \
    X("vel0", g_world.vel[0]) X("vel1", g_world.vel[1]) X("vel2", g_world.vel[2]) \
    X("q0", g_world.q[0]) X("q1", g_world.q[1]) X("q2", g_world.q[2]) X("q3", g_world.q[3]) \
    X("rate0", g_world.w[0]) X("rate1", g_world.w[1]) X("rate2", g_world.w[2]) \
    X("f0", g_world.f_body[0]) X("f1", g_world.f_body[1]) X("f2", g_world.f_body[2]) \
    X("on_ground", (double)g_world.on_ground) \
    X("battery_v", g_world.v_batt) \
    X("current_a", g_world.i_batt) \
    X("consumed_mah", g_world.consumed_mah) \
    X("delta_lat", g_world.delta_lat) \
    X("delta_lon", g_world.delta_lon) \
    X("pwm0", (double)hp_pwm_pulse(0)) X("pwm1", (double)hp_pwm_pulse(1)) \
    X("pwm2", (double)hp_pwm_pulse(2)) X("pwm3", (double)hp_pwm_pulse(3)) \
    X("pwm4", (double)hp_pwm_pulse(4)) X("pwm5", (double)hp_pwm_pulse(5)) \
    X("pwm6", (double)hp_pwm_pulse(6)) X("pwm7", (double)hp_pwm_pulse(7)) \
    X("sonar_range", physics_sonar_range(&g_world, &g_par, g_rig))

#define NAME_OF(name, expr) name ","
#define VALUE_OF(name, expr) if (k < max) out[k] = (expr); k++;

SIM_API const char *sim_truth_names(void) { return TRUTH_FIELDS(NAME_OF); }

SIM_API int sim_truth(double *out, int max)
{
    int k = 0;
    TRUTH_FIELDS(VALUE_OF)
    return k;
}

#define STATS_FIELDS(X) \
    X("boots", (double)E.boots) \
    X("watchdog_resets", (double)E.watchdog_resets) \
    X("brownouts", (double)E.brownouts) \
    X("reboots", (double)E.reboots) \
    X("bootloader_entries", (double)E.bootloader_entries) \
    X("empty_flash_boots", (double)E.empty_flash_boots) \
    X("polls", (double)E.polls) \
    X("idle_skips", (double)E.idle_skips) \
    X("idle_jumped", (double)E.idle_jumped) \
    X("link_bytes_in", (double)E.link_bytes_in) \
    X("link_bytes_out", (double)E.link_bytes_out) \
    X("link_corrupted", (double)E.link_corrupted) \
    X("link_dropped", (double)E.link_dropped) \
    X("link_queue_dropped", (double)(E.host_in.dropped + E.host_out.dropped)) \
    X("imu_samples", (double)E.icm.samples) \
    X("imu_reads", (double)E.icm.reads) \
    X("gps_pvt_sent", (double)E.gps.pvt_sent) \
    X("gps_nmea_sent", (double)E.gps.nmea_sent) \
    X("gps_cfg_acked", (double)E.gps.cfg_acked) \
    X("gps_baud", (double)E.gps.baud) \
    X("sonar_readings", (double)E.sonar.readings) \
    X("hx711_0_reads", (double)E.hx[0].reads) \
    X("hx711_1_reads", (double)E.hx[1].reads) \
    X("rc_frames", (double)E.rc.frames) \
    X("rpm0_edges", (double)E.rpm_edges[0]) \
    X("rpm1_edges", (double)E.rpm_edges[1])

SIM_API const char *sim_stats_names(void) { return STATS_FIELDS(NAME_OF); }

SIM_API int sim_stats(double *out, int max)
{
    int k = 0;
    STATS_FIELDS(VALUE_OF)
    return k;
}
