/*
 * hal.h on virtual peripherals; see host_port.h for the model.
 */
#include "host_port.h"

#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- state ------------------------------------------------------------ */

typedef struct {
    uint8_t *buf;
    size_t size;
    size_t head; /* next write */
    size_t tail; /* next read */
    size_t count;
} hp_ring;

typedef struct {
    hal_stream hs;
    hp_ring rx;
    hp_ring tx;
    uint32_t overruns;
    uint32_t baud;
    hal_parity parity;
    uint8_t stop_bits;
    uint64_t rx_taken;
    bool rx_used; /* read by the firmware since the reset: its interrupt is enabled */
    /* paced transmission */
    bool paced;
    uint64_t t_pace;      /* board time of the last pacing update */
    uint64_t credit;      /* bit-microseconds earned towards the next character */
    hp_ring line;         /* sent, not yet drained */
    uint32_t line_lost;
} hp_uart;

static uint8_t s_rx_host[HP_RX_RING_HOST], s_tx_host[HP_TX_RING_HOST];
static uint8_t s_rx_gps[HP_RX_RING_GPS], s_tx_gps[HP_TX_RING_GPS];
static uint8_t s_rx_sonar[HP_RX_RING_SONAR], s_tx_sonar[HP_TX_RING_SONAR];
static uint8_t s_rx_rc[HP_RX_RING_RC], s_tx_rc[HP_TX_RING_RC];

static hp_uart s_uart[HP_STREAM_COUNT];
static uint8_t s_line[HP_STREAM_COUNT][HP_LINE_BUF];

typedef struct {
    hal_edge q[HP_EDGE_QUEUE];
    size_t head, tail, count;
    uint32_t overruns;
    bool used; /* read by the firmware since the reset */
} hp_edgeq;

typedef struct {
    hp_gpio_write_cb on_write;
    hp_gpio_read_cb on_read;
    void *ctx;
    bool out;
    bool in;
    bool in_set;
} hp_gpio;

typedef struct {
    hal_can_frame q[HP_CAN_QUEUE];
    size_t head, tail, count;
} hp_canq;

typedef struct {
    jmp_buf *jb;
} hp_trap;

static struct {
    uint64_t now;
    hp_delay_policy delay_policy;
    uint64_t delay_total;
    uint32_t events;
    uint32_t irq_depth;
    hal_reset_cause cause;
    jmp_buf *trap;
    /* spi */
    hp_spi_xfer_cb spi_xfer;
    void *spi_ctx;
    uint32_t spi_transfers;
    /* gpio */
    hp_gpio gpio[HAL_PIN_COUNT];
    /* edges */
    hp_edgeq edges[HAL_EDGES_COUNT];
    /* adc */
    uint16_t adc_mv[HAL_ADC_COUNT];
    /* pwm */
    uint16_t pwm_pulse[CFG_PWM_CHANNELS];
    uint16_t pwm_rate[CFG_PWM_GROUPS];
    uint64_t pwm_time[CFG_PWM_CHANNELS];
    uint32_t pwm_writes[CFG_PWM_CHANNELS];
    hp_pwm_write_cb pwm_cb;
    void *pwm_ctx;
    /* can */
    hp_canq can_rx, can_bus;
    hal_can_frame can_mb[HP_CAN_MAILBOXES];
    size_t can_mb_n;
    uint64_t can_busy_until; /* when the first mailbox's frame is on the bus */
    bool can_mailboxes;      /* model the three mailboxes and wire time */
    /* watchdog */
    bool wdg_running;
    uint32_t wdg_timeout_ms;
    uint64_t wdg_deadline;
    uint32_t serial;
    /* hal_wait_until: the firmware idles until wait_deadline or a wake */
    bool waiting;
    uint64_t wait_deadline;
    uint64_t wait_calls, wakes;
} s;

static uint32_t s_noinit[HP_NOINIT_WORDS];
static uint8_t s_flash[HP_FLASH_SIZE];
static bool s_powered;

/* ---- rings -------------------------------------------------------------- */

static void ring_clear(hp_ring *r)
{
    r->head = r->tail = r->count = 0;
}

/* Both copy in at most two runs (the wrap), not byte by byte: the
 * emulator moves every telemetry byte through these rings. */
static size_t ring_put(hp_ring *r, const uint8_t *src, size_t n)
{
    size_t k = r->size - r->count < n ? r->size - r->count : n;
    if (k == 0) {
        return 0;
    }
    size_t first = r->size - r->head < k ? r->size - r->head : k;
    memcpy(r->buf + r->head, src, first);
    if (k > first) { /* the wrap: rare, and a libc call even for 0 bytes */
        memcpy(r->buf, src + first, k - first);
    }
    r->head = (r->head + k) % r->size;
    r->count += k;
    return k;
}

static size_t ring_get(hp_ring *r, uint8_t *dst, size_t max)
{
    size_t k = r->count < max ? r->count : max;
    if (k == 0) {
        return 0;
    }
    size_t first = r->size - r->tail < k ? r->size - r->tail : k;
    memcpy(dst, r->buf + r->tail, first);
    if (k > first) {
        memcpy(dst + first, r->buf, k - first);
    }
    r->tail = (r->tail + k) % r->size;
    r->count -= k;
    return k;
}

/* ---- stream ops --------------------------------------------------------- */

static hp_uart *uart_of(const hal_stream *st) { return (hp_uart *)st->ctx; }

static uint64_t s_now_for_uarts(void);

/* Paced UART: moves the characters the line rate allows since the last
 * update from the transmit ring onto the line. */
static void uart_progress_paced(hp_uart *u)
{
    uint64_t now = s_now_for_uarts();
    uint64_t el = now >= u->t_pace ? now - u->t_pace : 0; /* time set back: no credit */
    u->t_pace = now;
    if (u->tx.count == 0 || u->baud == 0) {
        u->credit = 0;
        return;
    }
    uint64_t bits = 1u + 8u + (u->parity != HAL_PARITY_NONE ? 1u : 0u) + u->stop_bits;
    uint64_t cost = bits * 1000000u; /* bit-microseconds per character at 1 baud */
    u->credit += el * u->baud;
    while (u->tx.count > 0 && u->credit >= cost) {
        uint8_t b = 0;
        (void)ring_get(&u->tx, &b, 1);
        if (ring_put(&u->line, &b, 1) == 0) {
            u->line_lost++;
        }
        u->credit -= cost;
    }
    if (u->tx.count == 0) {
        u->credit = 0;
    }
}

/* Only paced streams move on their own; the others' check inline (every
 * time advance looks at each stream: a call apiece showed in profiles). */
static inline void uart_progress(hp_uart *u)
{
    if (u->paced) {
        uart_progress_paced(u);
    }
}

static size_t op_read(const hal_stream *st, uint8_t *dst, size_t max)
{
    hp_uart *u = uart_of(st);
    u->rx_used = true;
    if (u->rx.count == 0) {
        return 0; /* most reads (the core polls every stream each pass) */
    }
    size_t n = ring_get(&u->rx, dst, max);
    u->rx_taken += n;
    return n;
}

static size_t op_write(const hal_stream *st, const uint8_t *src, size_t len)
{
    hp_uart *u = uart_of(st);
    uart_progress(u);
    if (u->paced && u->tx.count == 0) {
        u->t_pace = s_now_for_uarts(); /* the line was idle: start counting now */
        u->credit = 0;
    }
    return ring_put(&u->tx, src, len);
}

static size_t op_tx_free(const hal_stream *st)
{
    hp_uart *u = uart_of(st);
    uart_progress(u);
    return u->tx.size - u->tx.count;
}

static void op_configure(const hal_stream *st, uint32_t baud, hal_parity parity, uint8_t stop_bits)
{
    hp_uart *u = uart_of(st);
    uart_progress(u); /* what left at the old rate */
    u->baud = baud;
    u->parity = parity;
    u->stop_bits = stop_bits;
}

static void uart_setup(hp_stream_id id, uint8_t *rx, size_t rxn, uint8_t *tx, size_t txn)
{
    hp_uart *u = &s_uart[id];
    memset(u, 0, sizeof *u);
    u->hs.read = op_read;
    u->hs.write = op_write;
    u->hs.tx_free = op_tx_free;
    u->hs.configure = op_configure;
    u->hs.ctx = u;
    u->rx.buf = rx;
    u->rx.size = rxn;
    u->tx.buf = tx;
    u->tx.size = txn;
    u->line.buf = s_line[id];
    u->line.size = HP_LINE_BUF;
    u->stop_bits = 1;
}

static void uarts_reset(void)
{
    for (int i = 0; i < HP_STREAM_COUNT; i++) {
        hp_uart *u = &s_uart[i];
        ring_clear(&u->rx);
        ring_clear(&u->tx);
        ring_clear(&u->line);
        u->credit = 0;
        u->overruns = 0;
        u->baud = 0;
        u->parity = HAL_PARITY_NONE;
        u->stop_bits = 1;
        u->rx_used = false;
    }
}

static void check_powered(void)
{
    if (!s_powered) {
        hp_power_on();
    }
}

/* ---- whole board ----------------------------------------------------------- */

void hp_power_on(void)
{
    memset(&s, 0, sizeof s);
    uart_setup(HP_STREAM_HOST, s_rx_host, sizeof s_rx_host, s_tx_host, sizeof s_tx_host);
    uart_setup(HP_STREAM_GPS, s_rx_gps, sizeof s_rx_gps, s_tx_gps, sizeof s_tx_gps);
    uart_setup(HP_STREAM_SONAR, s_rx_sonar, sizeof s_rx_sonar, s_tx_sonar, sizeof s_tx_sonar);
    uart_setup(HP_STREAM_RC, s_rx_rc, sizeof s_rx_rc, s_tx_rc, sizeof s_tx_rc);
    memset(s_flash, 0xFF, sizeof s_flash);
    /* SRAM powers up with garbage: a fixed xorshift pattern, so code that
     * trusts noinit words without a check fails the same way every run. */
    uint32_t x = 0x9E3779B9u;
    for (size_t i = 0; i < HP_NOINIT_WORDS; i++) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        s_noinit[i] = x;
    }
    s.cause = HAL_RESET_POWER_ON;
    s.serial = 0x52304C4Bu;
    s_powered = true;
}

void hp_model_reset(hal_reset_cause cause)
{
    check_powered();
    uarts_reset();
    for (int i = 0; i < HAL_EDGES_COUNT; i++) {
        memset(&s.edges[i], 0, sizeof s.edges[i]);
    }
    for (int i = 0; i < HAL_PIN_COUNT; i++) {
        /* outputs return to their reset state (low); a listener hears it,
         * as a device on the pin would see the level drop */
        hp_gpio *g = &s.gpio[i];
        if (g->out && g->on_write != NULL) {
            g->on_write(g->ctx, (hal_pin)i, false, s.now);
        }
        g->out = false;
    }
    memset(s.pwm_pulse, 0, sizeof s.pwm_pulse);
    memset(s.pwm_rate, 0, sizeof s.pwm_rate);
    memset(&s.can_rx, 0, sizeof s.can_rx);
    memset(&s.can_bus, 0, sizeof s.can_bus);
    s.can_mb_n = 0;
    s.wdg_running = false;
    s.wdg_timeout_ms = 0;
    s.wdg_deadline = 0;
    s.events = 0;
    s.irq_depth = 0;
    s.cause = cause;
    s.waiting = false; /* a reset starts the core running */
}

/* ---- time ----------------------------------------------------------------- */

static void can_progress(void);

static uint64_t s_now_for_uarts(void) { return s.now; }

static void watchdog_check(void)
{
    can_progress();
    for (int i = 0; i < HP_STREAM_COUNT; i++) {
        uart_progress(&s_uart[i]);
    }
    if (s.wdg_running && s.now > s.wdg_deadline) {
        s.events |= HP_EVT_WATCHDOG;
    }
}

uint64_t hp_time_now(void) { return s.now; }

void hp_time_set(uint64_t t_us)
{
    check_powered();
    s.now = t_us;
    watchdog_check();
}

uint32_t hp_time_advance(uint64_t dt_us)
{
    check_powered();
    s.now += dt_us;
    watchdog_check();
    return s.events;
}

void hp_set_delay_policy(hp_delay_policy p) { s.delay_policy = p; }
uint64_t hp_delay_total_us(void) { return s.delay_total; }

uint32_t hal_time_us(void) { return (uint32_t)s.now; }
uint64_t hal_time_us64(void) { return s.now; }

void hal_delay_us(uint32_t us)
{
    s.delay_total += us;
    if (s.delay_policy == HP_DELAY_ADVANCES) {
        s.now += us;
        watchdog_check();
    }
}

/* The firmware cannot block inside a pass the caller is running: the wait
 * is recorded and ends when the caller sees it (hp_waiting), at the deadline
 * or at the first wake (an injected byte, a pushed edge, a CAN frame, a
 * hp_wake): what the chip's receive and capture interrupts would do. Room
 * made in a transmit ring is no wake: the core never idles with output
 * queued for that room (app.c). */
/* Input the firmware has not read yet, in a ring or queue it reads (one
 * it never touched since the reset stands for an interrupt left disabled,
 * such as the sonar's pulse capture while its serial output is used): as
 * an interrupt left pending, it ends a wait before it starts (a pass
 * bounded in work leaves some behind). */
static bool input_unread(void)
{
    for (int i = 0; i < HP_STREAM_COUNT; i++) {
        if (s_uart[i].rx_used && s_uart[i].rx.count > 0) {
            return true;
        }
    }
    for (int i = 0; i < HAL_EDGES_COUNT; i++) {
        if (s.edges[i].used && s.edges[i].count > 0) {
            return true;
        }
    }
    return s.can_rx.count > 0;
}

void hal_wait_until(uint64_t deadline_us)
{
    s.wait_calls++;
    s.wait_deadline = deadline_us;
    s.waiting = deadline_us > s.now && !input_unread();
}

void hp_wake(void)
{
    if (s.waiting) {
        s.wakes++;
    }
    s.waiting = false;
}

bool hp_waiting(void)
{
    if (s.waiting && s.now >= s.wait_deadline) {
        s.waiting = false;
    }
    return s.waiting;
}

uint64_t hp_wait_deadline(void) { return s.wait_deadline; }
uint64_t hp_wait_calls(void) { return s.wait_calls; }
uint64_t hp_wait_wakes(void) { return s.wakes; }

uint64_t hp_wait_skip(uint64_t next_event_us)
{
    check_powered();
    if (!hp_waiting()) {
        return s.now;
    }
    uint64_t t = s.wait_deadline < next_event_us ? s.wait_deadline : next_event_us;
    if (t > s.now) {
        s.now = t; /* nothing happens in between: no byte, edge or frame is due */
        watchdog_check();
    }
    (void)hp_waiting();
    return s.now;
}

uint32_t hal_irq_save(void) { return s.irq_depth++; }

void hal_irq_restore(uint32_t state)
{
    if (s.irq_depth == 0 || state != s.irq_depth - 1u) {
        fprintf(stderr, "host_port: unbalanced hal_irq_restore(%u) at depth %u\n", (unsigned)state,
                (unsigned)s.irq_depth);
        abort();
    }
    s.irq_depth = state;
}

uint32_t hp_irq_depth(void) { return s.irq_depth; }

/* ---- events and reboot ------------------------------------------------------ */

uint32_t hp_events(void) { return s.events; }

hp_run_result hp_run(void (*fn)(void *arg), void *arg)
{
    check_powered();
    jmp_buf jb;
    jmp_buf *volatile outer = s.trap;
    int r = setjmp(jb);
    if (r == 0) {
        s.trap = &jb;
        fn(arg);
        s.trap = outer;
        return HP_RUN_RETURNED;
    }
    s.trap = outer;
    return r == 2 ? HP_RUN_BOOTLOADER : HP_RUN_REBOOT;
}

static void call0(void *arg)
{
    void (*fn)(void);
    memcpy(&fn, arg, sizeof fn);
    fn();
}

hp_run_result hp_run0(void (*fn)(void))
{
    unsigned char box[sizeof fn];
    memcpy(box, &fn, sizeof fn);
    return hp_run(call0, box);
}

static _Noreturn void reboot_to(int code, uint32_t evt, const char *what)
{
    s.events |= evt;
    if (s.trap == NULL) {
        fprintf(stderr, "host_port: %s() called outside hp_run(): the caller cannot model the reset\n",
                what);
        abort();
    }
    longjmp(*s.trap, code);
}

void hal_reboot(void) { reboot_to(1, HP_EVT_REBOOT, "hal_reboot"); }
void hal_reboot_to_bootloader(void) { reboot_to(2, HP_EVT_BOOTLOADER, "hal_reboot_to_bootloader"); }

/* ---- streams ----------------------------------------------------------------- */

static bool stream_ok(hp_stream_id id) { return (unsigned)id < (unsigned)HP_STREAM_COUNT; }

const hal_stream *hp_stream(hp_stream_id id)
{
    check_powered();
    return stream_ok(id) ? &s_uart[id].hs : NULL;
}

const hal_stream *hal_stream_host(void) { return hp_stream(HP_STREAM_HOST); }
const hal_stream *hal_stream_gps(void) { return hp_stream(HP_STREAM_GPS); }
const hal_stream *hal_stream_sonar(void) { return hp_stream(HP_STREAM_SONAR); }
const hal_stream *hal_stream_rc(void) { return hp_stream(HP_STREAM_RC); }

uint32_t hal_stream_rx_overruns(const hal_stream *st)
{
    for (int i = 0; i < HP_STREAM_COUNT; i++) {
        if (st == &s_uart[i].hs) {
            return s_uart[i].overruns;
        }
    }
    return 0;
}

size_t hp_stream_inject(hp_stream_id id, const uint8_t *src, size_t n)
{
    check_powered();
    if (!stream_ok(id)) {
        return 0;
    }
    hp_uart *u = &s_uart[id];
    size_t k = ring_put(&u->rx, src, n);
    u->overruns += (uint32_t)(n - k);
    if (n > 0) {
        hp_wake(); /* the receive interrupt (an overrun interrupts too) */
    }
    return k;
}

size_t hp_stream_drain(hp_stream_id id, uint8_t *dst, size_t max)
{
    if (!stream_ok(id)) {
        return 0;
    }
    hp_uart *u = &s_uart[id];
    if (u->paced) {
        uart_progress(u);
        return ring_get(&u->line, dst, max);
    }
    return ring_get(&u->tx, dst, max);
}

void hp_stream_pace(hp_stream_id id, bool on)
{
    check_powered();
    if (!stream_ok(id)) {
        return;
    }
    hp_uart *u = &s_uart[id];
    u->paced = on;
    u->t_pace = s.now;
    u->credit = 0;
}

uint32_t hp_stream_line_lost(hp_stream_id id) { return stream_ok(id) ? s_uart[id].line_lost : 0; }

size_t hp_stream_rx_pending(hp_stream_id id) { return stream_ok(id) ? s_uart[id].rx.count : 0; }
size_t hp_stream_tx_pending(hp_stream_id id)
{
    if (!stream_ok(id)) {
        return 0;
    }
    uart_progress(&s_uart[id]);
    return s_uart[id].tx.count + s_uart[id].line.count;
}
uint32_t hp_stream_baud(hp_stream_id id) { return stream_ok(id) ? s_uart[id].baud : 0; }
hal_parity hp_stream_parity(hp_stream_id id) { return stream_ok(id) ? s_uart[id].parity : HAL_PARITY_NONE; }
uint8_t hp_stream_stop_bits(hp_stream_id id) { return stream_ok(id) ? s_uart[id].stop_bits : 0; }
uint64_t hp_stream_rx_taken(hp_stream_id id) { return stream_ok(id) ? s_uart[id].rx_taken : 0; }

/* ---- SPI ------------------------------------------------------------------- */

#define HP_SPI_MAX 256u

static int spi_xfer(const hal_spi_dev *d, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)d;
    static uint8_t scratch_rx[HP_SPI_MAX];
    static uint8_t scratch_tx[HP_SPI_MAX];
    if (n == 0) {
        return HAL_OK;
    }
    if (n > HP_SPI_MAX || (tx == NULL && rx == NULL)) {
        return HAL_ERR_ARG;
    }
    s.spi_transfers++;
    uint8_t *r = rx != NULL ? rx : scratch_rx;
    const uint8_t *t = tx;
    if (t == NULL) {
        memset(scratch_tx, 0xFF, n);
        t = scratch_tx;
    }
    if (s.spi_xfer == NULL) {
        memset(r, 0xFF, n);
        return HAL_OK;
    }
    return s.spi_xfer(s.spi_ctx, t, r, n) < 0 ? HAL_ERR_BUS : HAL_OK;
}

static const hal_spi_dev s_spi_imu = {spi_xfer, NULL};

const hal_spi_dev *hal_spi_imu(void) { return &s_spi_imu; }

void hp_spi_attach(hp_spi_xfer_cb xfer, void *ctx)
{
    check_powered();
    s.spi_xfer = xfer;
    s.spi_ctx = ctx;
}

uint32_t hp_spi_transfers(void) { return s.spi_transfers; }

/* ---- GPIO -------------------------------------------------------------------- */

static bool pin_ok(hal_pin pin) { return (unsigned)pin < (unsigned)HAL_PIN_COUNT; }

void hal_gpio_write(hal_pin pin, bool high)
{
    if (!pin_ok(pin)) {
        return;
    }
    hp_gpio *g = &s.gpio[pin];
    g->out = high;
    if (g->on_write != NULL) {
        g->on_write(g->ctx, pin, high, s.now);
    }
}

bool hal_gpio_read(hal_pin pin)
{
    if (!pin_ok(pin)) {
        return false;
    }
    hp_gpio *g = &s.gpio[pin];
    if (g->on_read != NULL) {
        return g->on_read(g->ctx, pin, s.now);
    }
    return g->in_set ? g->in : g->out;
}

void hp_gpio_attach(hal_pin pin, hp_gpio_write_cb on_write, hp_gpio_read_cb on_read, void *ctx)
{
    check_powered();
    if (!pin_ok(pin)) {
        return;
    }
    s.gpio[pin].on_write = on_write;
    s.gpio[pin].on_read = on_read;
    s.gpio[pin].ctx = ctx;
}

void hp_gpio_set_input(hal_pin pin, bool high)
{
    check_powered();
    if (pin_ok(pin)) {
        s.gpio[pin].in = high;
        s.gpio[pin].in_set = true;
    }
}

bool hp_gpio_output(hal_pin pin) { return pin_ok(pin) ? s.gpio[pin].out : false; }

/* ---- edges ----------------------------------------------------------------------- */

static bool edges_ok(hal_edges_id id) { return (unsigned)id < (unsigned)HAL_EDGES_COUNT; }

bool hp_edge_push(hal_edges_id id, uint32_t t_us, bool rising)
{
    check_powered();
    if (!edges_ok(id)) {
        return false;
    }
    hp_edgeq *q = &s.edges[id];
    if (q->count == HP_EDGE_QUEUE) {
        q->overruns++;
        hp_wake(); /* the capture interrupt fires even when its queue is full */
        return false;
    }
    q->q[q->head].t_us = t_us;
    q->q[q->head].rising = rising ? 1u : 0u;
    q->head = (q->head + 1u) % HP_EDGE_QUEUE;
    q->count++;
    hp_wake(); /* the capture or EXTI interrupt */
    return true;
}

size_t hp_edges_pending(hal_edges_id id) { return edges_ok(id) ? s.edges[id].count : 0; }

size_t hal_edges_read(hal_edges_id id, hal_edge *dst, size_t max)
{
    if (!edges_ok(id)) {
        return 0;
    }
    hp_edgeq *q = &s.edges[id];
    q->used = true;
    size_t k = 0;
    while (k < max && q->count > 0) {
        dst[k++] = q->q[q->tail];
        q->tail = (q->tail + 1u) % HP_EDGE_QUEUE;
        q->count--;
    }
    return k;
}

uint32_t hal_edges_overruns(hal_edges_id id) { return edges_ok(id) ? s.edges[id].overruns : 0; }

/* ---- ADC ---------------------------------------------------------------------------- */

void hp_adc_set_mv(hal_adc_ch ch, uint32_t mv)
{
    check_powered();
    if ((unsigned)ch >= (unsigned)HAL_ADC_COUNT) {
        return;
    }
    if (mv > HP_ADC_VREF_MV) {
        mv = HP_ADC_VREF_MV;
    }
    /* 12-bit conversion, rounded to the nearest code, read back in mV. */
    uint32_t code = (mv * 4095u + HP_ADC_VREF_MV / 2u) / HP_ADC_VREF_MV;
    s.adc_mv[ch] = (uint16_t)((code * HP_ADC_VREF_MV + 2047u) / 4095u);
}

uint16_t hal_adc_read_mv(hal_adc_ch ch)
{
    return (unsigned)ch < (unsigned)HAL_ADC_COUNT ? s.adc_mv[ch] : 0;
}

/* ---- PWM ---------------------------------------------------------------------------- */

int hal_pwm_set_rate(uint8_t group, uint16_t rate_hz)
{
    /* TIM at 1 MHz with a 16-bit ARR: 16 Hz .. 1 kHz is what the port offers. */
    if (group >= CFG_PWM_GROUPS || rate_hz < 16u || rate_hz > 1000u) {
        return HAL_ERR_ARG;
    }
    s.pwm_rate[group] = rate_hz;
    return HAL_OK;
}

void hal_pwm_write(uint8_t channel, uint16_t pulse_us)
{
    if (channel >= CFG_PWM_CHANNELS) {
        return;
    }
    s.pwm_pulse[channel] = pulse_us;
    s.pwm_time[channel] = s.now;
    s.pwm_writes[channel]++;
    if (s.pwm_cb != NULL) {
        s.pwm_cb(s.pwm_ctx, channel, pulse_us, s.now);
    }
}

uint16_t hal_pwm_read(uint8_t channel) { return channel < CFG_PWM_CHANNELS ? s.pwm_pulse[channel] : 0; }

void hp_pwm_attach(hp_pwm_write_cb on_write, void *ctx)
{
    check_powered();
    s.pwm_cb = on_write;
    s.pwm_ctx = ctx;
}

uint16_t hp_pwm_pulse(uint8_t channel) { return hal_pwm_read(channel); }
uint16_t hp_pwm_rate(uint8_t group) { return group < CFG_PWM_GROUPS ? s.pwm_rate[group] : 0; }
uint64_t hp_pwm_write_time(uint8_t channel) { return channel < CFG_PWM_CHANNELS ? s.pwm_time[channel] : 0; }
uint32_t hp_pwm_writes(uint8_t channel) { return channel < CFG_PWM_CHANNELS ? s.pwm_writes[channel] : 0; }

/* ---- CAN ------------------------------------------------------------------------------ */

static bool canq_put(hp_canq *q, const hal_can_frame *f)
{
    if (q->count == HP_CAN_QUEUE) {
        return false;
    }
    q->q[q->head] = *f;
    q->head = (q->head + 1u) % HP_CAN_QUEUE;
    q->count++;
    return true;
}

static bool canq_get(hp_canq *q, hal_can_frame *f)
{
    if (q->count == 0) {
        return false;
    }
    *f = q->q[q->tail];
    q->tail = (q->tail + 1u) % HP_CAN_QUEUE;
    q->count--;
    return true;
}

uint32_t hp_can_frame_time_us(uint8_t len)
{
    /* 11-bit data frame: 44 bits + 8 per data byte, about 3 stuff bits,
     * 3 bits intermission; 1 us per bit at 1 Mbit/s. */
    return 47u + 8u * len + 3u;
}

static void can_progress(void)
{
    while (s.can_mb_n > 0 && s.now >= s.can_busy_until && s.can_bus.count < HP_CAN_QUEUE) {
        (void)canq_put(&s.can_bus, &s.can_mb[0]);
        memmove(&s.can_mb[0], &s.can_mb[1], (s.can_mb_n - 1u) * sizeof s.can_mb[0]);
        s.can_mb_n--;
        if (s.can_mb_n > 0) {
            s.can_busy_until += hp_can_frame_time_us(s.can_mb[0].len);
        }
    }
}

bool hal_can_send(const hal_can_frame *f)
{
    if (f == NULL || f->len > 8u || f->id > 0x7FFu) {
        return false;
    }
    if (!s.can_mailboxes) {
        return canq_put(&s.can_bus, f);
    }
    can_progress();
    if (s.can_mb_n == HP_CAN_MAILBOXES) {
        return false;
    }
    if (s.can_mb_n == 0) {
        s.can_busy_until = s.now + hp_can_frame_time_us(f->len);
    }
    s.can_mb[s.can_mb_n++] = *f; /* sent in request order (TXFP) */
    return true;
}

bool hal_can_recv(hal_can_frame *f) { return f != NULL && canq_get(&s.can_rx, f); }

void hp_can_model_mailboxes(bool on)
{
    check_powered();
    s.can_mailboxes = on;
}

bool hp_can_inject(const hal_can_frame *f)
{
    check_powered();
    if (f == NULL || f->len > 8u || f->id > 0x7FFu) {
        return false;
    }
    bool ok = canq_put(&s.can_rx, f);
    hp_wake(); /* the FIFO interrupt (an overrun interrupts too) */
    return ok;
}

bool hp_can_drain(hal_can_frame *f)
{
    if (f == NULL) {
        return false;
    }
    can_progress();
    return canq_get(&s.can_bus, f);
}

/* ---- watchdog, identity, image ----------------------------------------------------------- */

void hal_watchdog_start(uint32_t timeout_ms)
{
    /* The IWDG cannot be stopped or slowed once running: a second start only
     * reloads, as on the chip (RM0090 21.3.2: writing 0xCCCC again). */
    if (!s.wdg_running) {
        s.wdg_running = true;
        s.wdg_timeout_ms = timeout_ms;
    }
    s.wdg_deadline = s.now + (uint64_t)s.wdg_timeout_ms * 1000u;
}

void hal_watchdog_kick(void)
{
    if (s.wdg_running && (s.events & HP_EVT_WATCHDOG) == 0) {
        s.wdg_deadline = s.now + (uint64_t)s.wdg_timeout_ms * 1000u;
    }
}

bool hp_watchdog_running(void) { return s.wdg_running; }
uint32_t hp_watchdog_timeout_ms(void) { return s.wdg_timeout_ms; }
uint64_t hp_watchdog_deadline_us(void) { return s.wdg_deadline; }

hal_reset_cause hal_reset_cause_get(void) { return s.cause; }
uint32_t hal_board_serial(void) { return s.serial; }
void hp_set_board_serial(uint32_t serial)
{
    check_powered();
    s.serial = serial;
}

const uint8_t *hal_image_base(void) { return s_flash; }
uint32_t hal_image_max_size(void) { return HP_FLASH_SIZE; }
uint8_t *hp_flash(void) { return s_flash; }

bool hp_flash_load(const uint8_t *img, size_t n)
{
    check_powered();
    if (n > HP_FLASH_SIZE || (img == NULL && n > 0)) {
        return false;
    }
    memset(s_flash, 0xFF, sizeof s_flash);
    if (n > 0) {
        memcpy(s_flash, img, n);
    }
    return true;
}

uint32_t *hal_noinit_words(size_t *count)
{
    if (count != NULL) {
        *count = HP_NOINIT_WORDS;
    }
    return s_noinit;
}
