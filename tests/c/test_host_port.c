#define _POSIX_C_SOURCE 200809L
/* The host port: every virtual peripheral against what hal.h promises. */
#include <signal.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "host_port.h"
#include "test_drv_util.h"

static void test_time_and_delay(void)
{
    hp_power_on();
    CHECK_EQ(hal_time_us64(), 0);
    hp_time_advance(1500);
    CHECK_EQ(hal_time_us(), 1500);
    hal_delay_us(7);
    CHECK_EQ(hal_time_us64(), 1507);
    hp_set_delay_policy(HP_DELAY_IGNORED);
    hal_delay_us(100);
    CHECK_EQ(hal_time_us64(), 1507);
    CHECK_EQ(hp_delay_total_us(), 107);
    /* the u32 clock wraps, the u64 one does not */
    hp_time_set(0x100000000ull + 5u);
    CHECK_EQ(hal_time_us(), 5);
    CHECK_EQ(hal_time_us64(), 0x100000005ull);
}

static void test_streams(void)
{
    hp_power_on();
    const hal_stream *g = hal_stream_gps();
    CHECK(g == hp_stream(HP_STREAM_GPS));
    uint8_t big[HP_RX_RING_GPS + 10];
    for (size_t i = 0; i < sizeof big; i++) {
        big[i] = (uint8_t)i;
    }
    CHECK_EQ(hp_stream_inject(HP_STREAM_GPS, big, sizeof big), HP_RX_RING_GPS);
    CHECK_EQ(hal_stream_rx_overruns(g), 10);
    CHECK_EQ(hal_stream_rx_overruns(hal_stream_host()), 0);
    uint8_t out[HP_RX_RING_GPS];
    CHECK_EQ(g->read(g, out, 100), 100);
    CHECK_EQ(out[0], 0);
    CHECK_EQ(out[99], 99);
    CHECK_EQ(g->read(g, out, sizeof out), HP_RX_RING_GPS - 100);
    CHECK_EQ(out[0], 100);
    CHECK_EQ(g->read(g, out, sizeof out), 0);
    CHECK_EQ(hp_stream_rx_taken(HP_STREAM_GPS), HP_RX_RING_GPS);
    /* ring wrap-around keeps order */
    CHECK_EQ(hp_stream_inject(HP_STREAM_GPS, big, 300), 300);
    CHECK_EQ(g->read(g, out, 300), 300);
    CHECK(memcmp(out, big, 300) == 0);

    /* transmit ring */
    const hal_stream *h = hal_stream_host();
    CHECK_EQ(h->tx_free(h), HP_TX_RING_HOST);
    uint8_t msg[3] = {1, 2, 3};
    CHECK_EQ(h->write(h, msg, 3), 3);
    CHECK_EQ(h->tx_free(h), HP_TX_RING_HOST - 3);
    uint8_t d[8];
    CHECK_EQ(hp_stream_drain(HP_STREAM_HOST, d, sizeof d), 3);
    CHECK_EQ(d[2], 3);
    uint8_t fill[HP_TX_RING_HOST + 5];
    memset(fill, 0xAA, sizeof fill);
    CHECK_EQ(h->write(h, fill, sizeof fill), HP_TX_RING_HOST);
    CHECK_EQ(h->tx_free(h), 0);

    const hal_stream *rc = hal_stream_rc();
    rc->configure(rc, 100000, HAL_PARITY_EVEN, 2);
    CHECK_EQ(hp_stream_baud(HP_STREAM_RC), 100000);
    CHECK_EQ(hp_stream_parity(HP_STREAM_RC), HAL_PARITY_EVEN);
    CHECK_EQ(hp_stream_stop_bits(HP_STREAM_RC), 2);
    CHECK(hp_stream(HP_STREAM_COUNT) == NULL);
}

static void test_paced_uart(void)
{
    hp_power_on();
    const hal_stream *g = hal_stream_gps();
    g->configure(g, 9600, HAL_PARITY_NONE, 1); /* 10 bits: 1041.7 us per byte */
    hp_stream_pace(HP_STREAM_GPS, true);
    uint8_t msg[10] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9}, out[16];
    size_t free0 = g->tx_free(g);
    CHECK_EQ(g->write(g, msg, 10), 10);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 0);
    hp_time_advance(1041);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 0);
    hp_time_advance(1);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 1);
    CHECK_EQ(out[0], 0);
    CHECK_EQ(g->tx_free(g), free0 - 9);
    hp_time_advance(10417 - 1042);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 9);
    CHECK_EQ(out[8], 9);
    CHECK_EQ(g->tx_free(g), free0);
    /* an idle line earns no credit: the next byte still takes a character time */
    hp_time_advance(100000);
    CHECK_EQ(g->write(g, msg, 1), 1);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 0);
    hp_time_advance(1042);
    CHECK_EQ(hp_stream_drain(HP_STREAM_GPS, out, sizeof out), 1);
    /* S.BUS framing, 100000 8E2: 12 bits, 120 us per byte */
    const hal_stream *rc = hal_stream_rc();
    rc->configure(rc, 100000, HAL_PARITY_EVEN, 2);
    hp_stream_pace(HP_STREAM_RC, true);
    CHECK_EQ(rc->write(rc, msg, 5), 5);
    hp_time_advance(599);
    CHECK_EQ(hp_stream_drain(HP_STREAM_RC, out, sizeof out), 4);
    hp_time_advance(1);
    CHECK_EQ(hp_stream_drain(HP_STREAM_RC, out, sizeof out), 1);
    /* nobody draining the host line: what overflows the line buffer is lost */
    const hal_stream *h = hal_stream_host();
    h->configure(h, 921600, HAL_PARITY_NONE, 1);
    hp_stream_pace(HP_STREAM_HOST, true);
    uint8_t big[1000];
    memset(big, 0x5A, sizeof big);
    for (int i = 0; i < 3; i++) {
        CHECK_EQ(h->write(h, big, sizeof big), sizeof big);
        hp_time_advance(20000); /* 1843 bytes' time: all of it leaves */
    }
    CHECK_EQ(hp_stream_line_lost(HP_STREAM_HOST), 3000 - HP_LINE_BUF);
    /* unconfigured UART: nothing leaves */
    hp_stream_pace(HP_STREAM_SONAR, true);
    const hal_stream *so = hal_stream_sonar();
    CHECK_EQ(so->write(so, msg, 2), 2);
    hp_time_advance(100000);
    CHECK_EQ(hp_stream_drain(HP_STREAM_SONAR, out, sizeof out), 0);
}

typedef struct {
    uint8_t last_tx[4];
    size_t n;
    int fail;
} spi_fake;

static int spi_cb(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    spi_fake *f = ctx;
    f->n = n;
    memcpy(f->last_tx, tx, n < 4 ? n : 4);
    for (size_t i = 0; i < n; i++) {
        rx[i] = (uint8_t)(0x40 + i);
    }
    return f->fail ? -1 : 0;
}

static void test_spi(void)
{
    hp_power_on();
    const hal_spi_dev *s = hal_spi_imu();
    uint8_t tx[3] = {0xF5, 0, 0}, rx[3] = {0, 0, 0};
    CHECK_EQ(s->xfer(s, tx, rx, 3), HAL_OK);
    CHECK_EQ(rx[0], 0xFF); /* nobody on the bus */
    CHECK_EQ(rx[2], 0xFF);
    spi_fake f = {{0}, 0, 0};
    hp_spi_attach(spi_cb, &f);
    CHECK_EQ(s->xfer(s, tx, rx, 3), HAL_OK);
    CHECK_EQ(f.n, 3);
    CHECK_EQ(f.last_tx[0], 0xF5);
    CHECK_EQ(rx[1], 0x41);
    CHECK_EQ(s->xfer(s, tx, NULL, 2), HAL_OK); /* rx may be NULL */
    f.fail = 1;
    CHECK_EQ(s->xfer(s, tx, rx, 1), HAL_ERR_BUS);
    CHECK_EQ(hp_spi_transfers(), 4);
    f.fail = 0;
    CHECK_EQ(s->xfer(s, NULL, rx, 2), HAL_OK); /* tx NULL: the port clocks 0xFF */
    CHECK_EQ(f.last_tx[0], 0xFF);
    static uint8_t big[300];
    CHECK_EQ(s->xfer(s, big, big, sizeof big), HAL_ERR_ARG);
    CHECK_EQ(s->xfer(s, tx, rx, 0), HAL_OK);
}

typedef struct {
    int writes;
    bool level;
    uint64_t t;
} gpio_fake;

static void gw(void *ctx, hal_pin pin, bool high, uint64_t t_us)
{
    gpio_fake *g = ctx;
    (void)pin;
    g->writes++;
    g->level = high;
    g->t = t_us;
}

static bool gr(void *ctx, hal_pin pin, uint64_t t_us)
{
    gpio_fake *g = ctx;
    (void)pin;
    (void)t_us;
    return !g->level;
}

static void test_gpio(void)
{
    hp_power_on();
    hal_gpio_write(HAL_PIN_LED_STATUS, true);
    CHECK(hp_gpio_output(HAL_PIN_LED_STATUS));
    CHECK(hal_gpio_read(HAL_PIN_LED_STATUS)); /* reads back its output */
    hp_gpio_set_input(HAL_PIN_SAFETY_BUTTON, false);
    CHECK(!hal_gpio_read(HAL_PIN_SAFETY_BUTTON));
    gpio_fake g = {0, false, 0};
    hp_gpio_attach(HAL_PIN_HX711_0_SCK, gw, NULL, &g);
    hp_gpio_attach(HAL_PIN_HX711_0_DOUT, NULL, gr, &g);
    hp_time_advance(42);
    hal_gpio_write(HAL_PIN_HX711_0_SCK, true);
    CHECK_EQ(g.writes, 1);
    CHECK_EQ(g.t, 42);
    CHECK(!hal_gpio_read(HAL_PIN_HX711_0_DOUT));
    hal_gpio_write(HAL_PIN_HX711_0_SCK, false);
    CHECK(hal_gpio_read(HAL_PIN_HX711_0_DOUT));
    /* a reset drops a high output, and the device on the pin sees it */
    hal_gpio_write(HAL_PIN_HX711_0_SCK, true);
    CHECK_EQ(g.writes, 3);
    hp_model_reset(HAL_RESET_SOFTWARE);
    CHECK_EQ(g.writes, 4);
    CHECK(!g.level);
    CHECK(!hp_gpio_output(HAL_PIN_HX711_0_SCK));
    hp_model_reset(HAL_RESET_SOFTWARE); /* already low: nothing to tell */
    CHECK_EQ(g.writes, 4);
}

static void test_edges(void)
{
    hp_power_on();
    for (uint32_t i = 0; i < HP_EDGE_QUEUE + 3; i++) {
        bool ok = hp_edge_push(HAL_EDGES_RPM0, 100 * i, true);
        CHECK(ok == (i < HP_EDGE_QUEUE));
    }
    CHECK_EQ(hal_edges_overruns(HAL_EDGES_RPM0), 3);
    CHECK_EQ(hal_edges_overruns(HAL_EDGES_RPM1), 0);
    hal_edge e[10];
    CHECK_EQ(hal_edges_read(HAL_EDGES_RPM0, e, 10), 10);
    CHECK_EQ(e[0].t_us, 0);
    CHECK_EQ(e[9].t_us, 900);
    CHECK_EQ(e[9].rising, 1);
    CHECK_EQ(hp_edges_pending(HAL_EDGES_RPM0), HP_EDGE_QUEUE - 10);
    CHECK_EQ(hal_edges_read(HAL_EDGES_COUNT, e, 10), 0);
}

typedef struct {
    int n;
    uint8_t ch;
    uint16_t us;
    uint64_t t;
} pwm_seen;

static void pwm_cb(void *ctx, uint8_t channel, uint16_t pulse_us, uint64_t t_us)
{
    pwm_seen *p = ctx;
    p->n++;
    p->ch = channel;
    p->us = pulse_us;
    p->t = t_us;
}

static void test_pwm_listener_identity_flash(void)
{
    hp_power_on();
    pwm_seen seen = {0, 0, 0, 0};
    hp_pwm_attach(pwm_cb, &seen);
    hp_time_set(4321);
    hal_pwm_write(6, 1900);
    CHECK_EQ(seen.n, 1);
    CHECK_EQ(seen.ch, 6);
    CHECK_EQ(seen.us, 1900);
    CHECK_EQ(seen.t, 4321);
    hal_pwm_write(8, 1000); /* no such channel: ignored */
    CHECK_EQ(seen.n, 1);
    CHECK_EQ(hp_pwm_pulse(8), 0);
    hp_set_board_serial(0x12345678u);
    CHECK_EQ(hal_board_serial(), 0x12345678u);
    hal_watchdog_start(250);
    CHECK_EQ(hp_watchdog_timeout_ms(), 250);
    CHECK_EQ(hp_watchdog_deadline_us(), 4321 + 250000);
    hal_watchdog_start(10); /* the IWDG cannot be shortened once running */
    CHECK_EQ(hp_watchdog_timeout_ms(), 250);
    hp_flash()[0x200] = 0x52; /* what a flasher model writes is what the image reads */
    CHECK_EQ(hal_image_base()[0x200], 0x52);
    CHECK_EQ(hp_time_now(), 4321);
}

static void test_adc_pwm_can(void)
{
    hp_power_on();
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1000);
    /* 12 bits over 3.3 V: 0.806 mV per code; 1000 mV -> code 1241 -> 1000 mV */
    CHECK_NEAR(hal_adc_read_mv(HAL_ADC_BATTERY_V), 1000, 1);
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 5000);
    CHECK_EQ(hal_adc_read_mv(HAL_ADC_BATTERY_I), 3300);

    CHECK_EQ(hal_pwm_set_rate(0, 50), HAL_OK);
    CHECK_EQ(hal_pwm_set_rate(2, 50), HAL_ERR_ARG);
    CHECK_EQ(hal_pwm_set_rate(1, 5), HAL_ERR_ARG);
    CHECK_EQ(hp_pwm_rate(0), 50);
    hp_time_set(777);
    hal_pwm_write(3, 1234);
    CHECK_EQ(hal_pwm_read(3), 1234);
    CHECK_EQ(hp_pwm_pulse(3), 1234);
    CHECK_EQ(hp_pwm_write_time(3), 777);
    CHECK_EQ(hp_pwm_writes(3), 1);

    hal_can_frame f = {0x7A0, 3, {1, 2, 3}}, g;
    CHECK(hp_can_inject(&f));
    CHECK(hal_can_recv(&g));
    CHECK_EQ(g.id, 0x7A0);
    CHECK_EQ(g.data[2], 3);
    CHECK(!hal_can_recv(&g));
    f.id = 0x7A1;
    f.len = 8;
    /* default: a queue drained at once */
    for (unsigned i = 0; i < HP_CAN_QUEUE; i++) {
        CHECK(hal_can_send(&f));
    }
    CHECK(!hal_can_send(&f));
    for (unsigned i = 0; i < HP_CAN_QUEUE; i++) {
        CHECK(hp_can_drain(&g));
    }
    CHECK(!hp_can_drain(&g));
    /* the bxCAN model */
    hp_can_model_mailboxes(true);
    CHECK(hal_can_send(&f));
    CHECK(!hp_can_drain(&g)); /* still on the wire */
    CHECK_EQ(hp_can_frame_time_us(8), 114);
    hp_time_advance(113);
    CHECK(!hp_can_drain(&g));
    hp_time_advance(1);
    CHECK(hp_can_drain(&g));
    CHECK_EQ(g.id, 0x7A1);
    f.len = 9;
    CHECK(!hal_can_send(&f));
    /* three mailboxes, sent in order, one frame time each */
    for (uint8_t i = 0; i < HP_CAN_MAILBOXES; i++) {
        f.len = 8;
        f.data[0] = i;
        CHECK(hal_can_send(&f));
    }
    CHECK(!hal_can_send(&f));
    hp_time_advance(114);
    CHECK(hal_can_send(&f)); /* the first one left its mailbox */
    hp_time_advance(3 * 114);
    for (uint8_t i = 0; i < 4; i++) {
        CHECK(hp_can_drain(&g));
        CHECK_EQ(g.data[0], i < 3 ? i : 2);
    }
    CHECK(!hp_can_drain(&g));
    /* nobody draining the bus: after HP_CAN_QUEUE frames the mailboxes jam */
    unsigned sent = 0;
    for (unsigned i = 0; i < HP_CAN_QUEUE + 10; i++) {
        sent += hal_can_send(&f) ? 1u : 0u;
        hp_time_advance(200);
    }
    CHECK_EQ(sent, HP_CAN_QUEUE + HP_CAN_MAILBOXES);
}

static void test_watchdog(void)
{
    hp_power_on();
    CHECK(!hp_watchdog_running());
    hal_watchdog_start(100);
    CHECK_EQ(hp_time_advance(99000), 0);
    hal_watchdog_kick();
    CHECK_EQ(hp_time_advance(100000), 0); /* exactly at the deadline: still alive */
    CHECK_EQ(hp_time_advance(1), HP_EVT_WATCHDOG);
    hal_watchdog_kick(); /* too late: a kick cannot undo an expiry */
    CHECK(hp_events() & HP_EVT_WATCHDOG);
    hp_model_reset(HAL_RESET_WATCHDOG);
    CHECK_EQ(hal_reset_cause_get(), HAL_RESET_WATCHDOG);
    CHECK(!hp_watchdog_running());
    CHECK_EQ(hp_events(), 0);
    /* a hung loop (no kicks) with the delay policy advancing time */
    hal_watchdog_start(10);
    hal_delay_us(10001);
    CHECK(hp_events() & HP_EVT_WATCHDOG);
}

static int g_after_reboot;

static void reboots(void)
{
    hal_reboot();
    g_after_reboot = 1; /* must never run */
}

static void to_bootloader(void *arg)
{
    (void)arg;
    hal_reboot_to_bootloader();
    g_after_reboot = 1;
}

static void plain(void) {}

static void nested(void *arg)
{
    int *r = arg;
    *r = (int)hp_run0(plain);
    hal_reboot();
}

static void test_reboot_and_reset(void)
{
    hp_power_on();
    size_t nw = 0;
    uint32_t *w = hal_noinit_words(&nw);
    CHECK_EQ(nw, HP_NOINIT_WORDS);
    CHECK(w[0] != 0 && w[0] != w[1]); /* power-on garbage */
    uint32_t power_on_word = w[0];
    w[0] = 0xDEADBEEFu;
    hal_pwm_write(0, 1500);
    hp_stream_inject(HP_STREAM_HOST, (const uint8_t *)"ab", 2);
    uint8_t img[16] = {1, 2, 3, 4};
    CHECK(hp_flash_load(img, sizeof img));

    g_after_reboot = 0;
    CHECK_EQ(hp_run0(reboots), HP_RUN_REBOOT);
    CHECK_EQ(g_after_reboot, 0);
    CHECK(hp_events() & HP_EVT_REBOOT);
    CHECK_EQ(hp_run(to_bootloader, NULL), HP_RUN_BOOTLOADER);
    CHECK(hp_events() & HP_EVT_BOOTLOADER);
    CHECK_EQ(g_after_reboot, 0);
    CHECK_EQ(hp_run0(plain), HP_RUN_RETURNED);
    int inner = -1;
    CHECK_EQ(hp_run(nested, &inner), HP_RUN_REBOOT);
    CHECK_EQ(inner, HP_RUN_RETURNED);

    hp_model_reset(HAL_RESET_SOFTWARE);
    CHECK_EQ(hal_reset_cause_get(), HAL_RESET_SOFTWARE);
    CHECK_EQ(hal_noinit_words(NULL)[0], 0xDEADBEEFu); /* survives */
    CHECK_EQ(hal_image_base()[3], 4);                 /* flash survives */
    CHECK_EQ(hal_image_base()[16], 0xFF);             /* erased beyond the image */
    CHECK_EQ(hal_image_max_size(), HP_FLASH_SIZE);
    CHECK_EQ(hal_pwm_read(0), 0);                     /* timers stopped */
    CHECK_EQ(hp_stream_rx_pending(HP_STREAM_HOST), 0); /* rings are RAM */

    hp_power_on();
    CHECK_EQ(hal_noinit_words(NULL)[0], power_on_word); /* same garbage every power-on */
    CHECK_EQ(hal_reset_cause_get(), HAL_RESET_POWER_ON);
    CHECK_EQ(hal_image_base()[0], 0xFF);
    CHECK(!hp_flash_load(img, HP_FLASH_SIZE + 1u));
}

/* Outside hp_run there is nobody to model the reset: the port must not
 * return (it aborts with a message). Checked in a child process. */
static void test_reboot_outside_run_aborts(void)
{
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        if (freopen("/dev/null", "w", stderr) == NULL) {
            _exit(3);
        }
        hp_power_on();
        hal_reboot();
        _exit(0); /* must not get here */
    }
    int st = 0;
    CHECK_EQ(waitpid(pid, &st, 0), pid);
    CHECK(WIFSIGNALED(st) && WTERMSIG(st) == SIGABRT);
}

static void test_irq_nesting(void)
{
    hp_power_on();
    uint32_t a = hal_irq_save();
    uint32_t b = hal_irq_save();
    CHECK_EQ(hp_irq_depth(), 2);
    hal_irq_restore(b);
    hal_irq_restore(a);
    CHECK_EQ(hp_irq_depth(), 0);
}

/* hal_wait_until: the wait ends at its deadline, never later, and at once
 * when an interrupt's worth of input arrives; hp_wait_skip jumps board time
 * to the earliest pending event, capped by the deadline. */
static void test_wait_until(void)
{
    hp_power_on();
    hp_time_set(1000);
    CHECK(!hp_waiting());
    hal_wait_until(1000); /* a deadline already reached: no wait */
    CHECK(!hp_waiting());
    hal_wait_until(5000);
    CHECK(hp_waiting());
    CHECK_EQ(hp_wait_deadline(), 5000);
    /* the earliest pending event comes first: time jumps to it, the wait goes on */
    CHECK_EQ(hp_wait_skip(3000), 3000);
    CHECK_EQ(hp_time_now(), 3000);
    CHECK(hp_waiting());
    /* an event after the deadline: time stops at the deadline, the wait ends */
    CHECK_EQ(hp_wait_skip(9000), 5000);
    CHECK_EQ(hp_time_now(), 5000);
    CHECK(!hp_waiting());
    /* not waiting: no jump at all */
    CHECK_EQ(hp_wait_skip(7000), 5000);
    /* an event in the past never moves time backwards */
    hal_wait_until(8000);
    CHECK_EQ(hp_wait_skip(100), 5000);
    CHECK(hp_waiting());
    /* reaching the deadline by plain time advance ends the wait too */
    (void)hp_time_advance(3000);
    CHECK(!hp_waiting());

    /* each kind of input ends a wait at once */
    uint8_t b = 0x55;
    hal_wait_until(20000);
    CHECK(hp_waiting());
    CHECK_EQ(hp_stream_inject(HP_STREAM_HOST, &b, 1), 1);
    CHECK(!hp_waiting());
    hal_wait_until(20000);
    CHECK(hp_edge_push(HAL_EDGES_IMU_DRDY, 8100, true));
    CHECK(!hp_waiting());
    hal_wait_until(20000);
    hal_can_frame f = {.id = 0x123, .len = 1, .data = {7}};
    CHECK(hp_can_inject(&f));
    CHECK(!hp_waiting());
    /* input left unread is an interrupt still pending: no wait starts */
    hal_wait_until(20000);
    CHECK(!hp_waiting());
    hal_can_frame g;
    CHECK(hal_can_recv(&g));
    hal_wait_until(20000);
    CHECK(hp_waiting());
    hp_wake();
    CHECK(!hp_waiting());
    CHECK_EQ(hp_wait_wakes(), 4);
    /* a ring the firmware reads holding a byte declines the wait; one it
     * never read (an interrupt left disabled) does not */
    const hal_stream *gs = hal_stream_gps();
    uint8_t rd[4];
    (void)gs->read(gs, rd, sizeof rd);
    CHECK_EQ(hp_stream_inject(HP_STREAM_GPS, &b, 1), 1);
    hal_wait_until(20000);
    CHECK(!hp_waiting());
    CHECK_EQ(gs->read(gs, rd, sizeof rd), 1);
    CHECK_EQ(hp_stream_inject(HP_STREAM_SONAR, &b, 1), 1);
    hal_wait_until(20000);
    CHECK(hp_waiting());
    /* a reset starts the core running */
    hal_wait_until(20000);
    hp_model_reset(HAL_RESET_SOFTWARE);
    CHECK(!hp_waiting());
    /* draining the transmit ring is no wake (the core never idles on it) */
    hal_wait_until(20000);
    const hal_stream *h = hal_stream_host();
    CHECK_EQ(h->write(h, &b, 1), 1);
    uint8_t out[4];
    CHECK_EQ(hp_stream_drain(HP_STREAM_HOST, out, sizeof out), 1);
    CHECK(hp_waiting());
    /* the watchdog still expires across a jump: the wait never hides it */
    hp_power_on();
    hal_watchdog_start(10);
    hal_wait_until(50000);
    (void)hp_wait_skip(UINT64_MAX);
    CHECK_EQ(hp_time_now(), 50000);
    CHECK(hp_events() & HP_EVT_WATCHDOG);
}

int main(void)
{
    RUN(test_time_and_delay);
    RUN(test_streams);
    RUN(test_paced_uart);
    RUN(test_spi);
    RUN(test_gpio);
    RUN(test_edges);
    RUN(test_adc_pwm_can);
    RUN(test_pwm_listener_identity_flash);
    RUN(test_watchdog);
    RUN(test_reboot_and_reset);
    RUN(test_irq_nesting);
    RUN(test_reboot_outside_run_aborts);
    RUN(test_wait_until);
    return test_summary("test_host_port");
}
