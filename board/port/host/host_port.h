/*
 * The host port: hal.h on virtual peripherals, plus this API through which
 * the C unit tests and the emulator (sim/) play the outside world.
 *
 * Model
 *  - Time: one 64-bit microsecond clock, advanced only by the caller
 *    (hp_time_advance / hp_time_set) and, if the delay policy says so, by
 *    hal_delay_us. No wall clock is ever read. hal_time_us() is its low 32
 *    bits.
 *  - Streams: four UARTs (HP_STREAM_HOST/GPS/SONAR/RC) with receive and
 *    transmit rings of the real port's sizes (HP_RX_RING_*, HP_TX_RING_*).
 *    The caller injects received bytes (what does not fit is dropped and
 *    counted as an overrun, as the ISR would) and drains transmitted ones.
 *    Line settings (baud, parity, stop bits) are recorded for the caller.
 *    By default hp_stream_drain takes bytes straight from the transmit
 *    ring. With hp_stream_pace(id, true) the UART sends at its configured
 *    line rate instead: as board time passes, bytes leave the ring (so
 *    tx_free grows only as fast as the real UART empties it) onto the
 *    modelled line, one character per (1 start + 8 data + parity + stop)
 *    bits at the baud, and hp_stream_drain reads the line; HP_LINE_BUF
 *    bytes left unread there are lost (counted by hp_stream_line_lost), as
 *    on a wire nobody listens to. An unconfigured UART (baud 0) sends
 *    nothing.
 *  - SPI: one device callback on the IMU bus; with none attached the bus
 *    reads 0xFF (MISO pulled up, nobody driving it).
 *  - GPIO: per pin, an optional write listener and read provider; without a
 *    provider a pin reads its input level (hp_gpio_set_input) or, if never
 *    set, what was last written.
 *  - Edges: per hal_edges_id a queue of HP_EDGE_QUEUE entries.
 *  - ADC: millivolts set by the caller, quantised as the 12-bit converter
 *    with a 3.3 V reference does.
 *  - PWM: the compare value written and each group's rate, with a write
 *    listener.
 *  - CAN: a receive ring of HP_CAN_QUEUE frames. Transmit, by default: a
 *    queue of HP_CAN_QUEUE frames the caller drains at once (what a main
 *    loop that polls far faster than frames take on the wire sees). With
 *    hp_can_model_mailboxes(true): the three bxCAN mailboxes, each frame
 *    leaving its mailbox onto the modelled bus (where hp_can_drain finds
 *    it) after its time on the wire at 1 Mbit/s (hp_can_frame_time_us, in
 *    board time); with HP_CAN_QUEUE frames undrained on the bus nothing is
 *    acknowledged and the mailboxes stay full, as on a bus with no other
 *    node. A caller that runs app_poll once per millisecond gets at most
 *    three frames out per pass in that mode.
 *  - Watchdog: once started it expires when board time passes its deadline
 *    (last kick + timeout) without a kick; hp_events() reports it and the
 *    caller models the reset (hp_model_reset + app_init).
 *  - Reboot: hal_reboot() and hal_reboot_to_bootloader() do not return:
 *    they record the request and longjmp() to the innermost hp_run() on
 *    the stack, which returns HP_RUN_REBOOT / HP_RUN_BOOTLOADER. Called
 *    outside any hp_run() they print the request and abort() (a bug in the
 *    caller). So the emulator runs `hp_run0(app_poll)` instead of
 *    `app_poll()`, and the firmware's "does not return" holds.
 *  - Reset model: hp_model_reset(cause) does what a reset does to the
 *    peripherals (rings and queues emptied, PWM outputs stopped (read 0),
 *    watchdog stopped, GPIO outputs low (write listeners of pins that were
 *    high are told), CAN emptied) and keeps what
 *    survives one (board time, attached device models, flash, the noinit
 *    words, ADC inputs). hal_reset_cause_get() then reports `cause`.
 *  - Flash: a 1 MiB buffer (erased = 0xFF) standing in for the F405's flash
 *    from 0x08000000; hal_image_base() points at its start.
 *  - Noinit: HP_NOINIT_WORDS words, filled with a fixed pseudo-random
 *    pattern at power-on (as SRAM comes up with garbage), kept across
 *    hp_model_reset.
 *
 * Not thread-safe: the emulator and the tests drive it from one thread.
 * hal_irq_save/restore only count nesting (hp_irq_depth).
 */
#ifndef HOST_PORT_H
#define HOST_PORT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"

/* Ring sizes of the real port (bytes). */
#ifndef HP_RX_RING_HOST
#define HP_RX_RING_HOST 1024u
#endif
#ifndef HP_TX_RING_HOST
#define HP_TX_RING_HOST 2048u
#endif
#ifndef HP_RX_RING_GPS
#define HP_RX_RING_GPS 512u
#endif
#ifndef HP_TX_RING_GPS
#define HP_TX_RING_GPS 256u
#endif
#ifndef HP_RX_RING_SONAR
#define HP_RX_RING_SONAR 64u
#endif
#ifndef HP_TX_RING_SONAR
#define HP_TX_RING_SONAR 16u
#endif
#ifndef HP_RX_RING_RC
#define HP_RX_RING_RC 128u
#endif
#ifndef HP_TX_RING_RC
#define HP_TX_RING_RC 16u
#endif
#ifndef HP_LINE_BUF
#define HP_LINE_BUF 2048u /* per stream: paced bytes sent but not yet drained */
#endif
#ifndef HP_EDGE_QUEUE
#define HP_EDGE_QUEUE 32u /* per source, as board/port/stm32f405 CFG_EDGE_QUEUE */
#endif
#ifndef HP_CAN_QUEUE
#define HP_CAN_QUEUE 32u /* receive ring (CFG_CAN_RX_RING) and frames on the modelled bus */
#endif
#define HP_CAN_MAILBOXES 3u /* bxCAN transmit mailboxes (RM0090 32.7.1) */
#ifndef HP_NOINIT_WORDS
#define HP_NOINIT_WORDS 8u
#endif
#define HP_FLASH_SIZE (1024u * 1024u)
#define HP_FLASH_BASE_ADDR 0x08000000u
#define HP_ADC_VREF_MV 3300u

typedef enum {
    HP_STREAM_HOST = 0,
    HP_STREAM_GPS,
    HP_STREAM_SONAR,
    HP_STREAM_RC,
    HP_STREAM_COUNT
} hp_stream_id;

/* ---- whole board ------------------------------------------------------ */

/* Power-on: time 0, every peripheral idle, callbacks detached, flash
 * erased, noinit words filled with the power-on pattern, cause POWER_ON. */
void hp_power_on(void);
/* Models a reset (see the header comment); the caller then calls app_init. */
void hp_model_reset(hal_reset_cause cause);

/* ---- time ------------------------------------------------------------- */

uint64_t hp_time_now(void);
void hp_time_set(uint64_t t_us);
/* Advances board time; returns hp_events() afterwards (so a watchdog
 * expiry during the step is seen at once). */
uint32_t hp_time_advance(uint64_t dt_us);

typedef enum {
    HP_DELAY_ADVANCES = 0, /* default: hal_delay_us(n) advances board time by n */
    HP_DELAY_IGNORED = 1,  /* hal_delay_us only counts (time stays where the caller put it) */
} hp_delay_policy;
void hp_set_delay_policy(hp_delay_policy p);
/* Total microseconds asked of hal_delay_us since power-on. */
uint64_t hp_delay_total_us(void);

/* ---- idle wait (hal_wait_until) ----------------------------------------- */
/*
 * hal_wait_until(d) returns at once (the caller runs the passes) and leaves
 * the firmware waiting: hp_waiting() is true until board time reaches d or a
 * wake ends it. Wakes are what the chip's interrupts are: a byte injected
 * into a receive ring, an edge pushed, a CAN frame injected, hp_wake() (a
 * device the caller models, such as an HX711 data-ready level), and any
 * reset. Room made in a transmit ring is not one: the core does not idle
 * while it has output queued for that room. A caller that runs app_poll only while !hp_waiting() skips
 * the passes that would find nothing to do.
 */
void hp_wake(void);
bool hp_waiting(void);
uint64_t hp_wait_deadline(void);
/* If waiting: board time jumps to the earlier of the deadline and
 * next_event_us (the caller's next modelled event; never backwards, never
 * past the deadline), and the wait ends there if the deadline is reached.
 * Returns board time. */
uint64_t hp_wait_skip(uint64_t next_event_us);
uint64_t hp_wait_calls(void); /* hal_wait_until calls since power-on */
uint64_t hp_wait_wakes(void); /* waits ended early by a wake */

/* ---- events the caller must act on ------------------------------------- */

#define HP_EVT_WATCHDOG 0x1u   /* the watchdog expired */
#define HP_EVT_REBOOT 0x2u     /* hal_reboot() was called */
#define HP_EVT_BOOTLOADER 0x4u /* hal_reboot_to_bootloader() was called */
/* Pending events (bits above); hp_model_reset clears them. */
uint32_t hp_events(void);

typedef enum {
    HP_RUN_RETURNED = 0,   /* fn returned normally */
    HP_RUN_REBOOT = 1,     /* fn called hal_reboot() */
    HP_RUN_BOOTLOADER = 2, /* fn called hal_reboot_to_bootloader() */
} hp_run_result;
/* Calls fn(arg) with a reboot trap (setjmp); nests. */
hp_run_result hp_run(void (*fn)(void *arg), void *arg);
/* Same for a void(void) entry point such as app_init or app_poll. */
hp_run_result hp_run0(void (*fn)(void));

/* ---- streams ------------------------------------------------------------ */

const hal_stream *hp_stream(hp_stream_id id);
/* Puts received bytes into the receive ring; returns how many fitted (the
 * rest count as rx overruns). */
size_t hp_stream_inject(hp_stream_id id, const uint8_t *src, size_t n);
/* Takes up to max transmitted bytes out of the transmit ring. */
size_t hp_stream_drain(hp_stream_id id, uint8_t *dst, size_t max);
size_t hp_stream_rx_pending(hp_stream_id id);
size_t hp_stream_tx_pending(hp_stream_id id);
/* Line settings last configured (0 / NONE / 1 before any configure). */
uint32_t hp_stream_baud(hp_stream_id id);
hal_parity hp_stream_parity(hp_stream_id id);
uint8_t hp_stream_stop_bits(hp_stream_id id);
/* Paced transmission (see the header comment); off at power-on. */
void hp_stream_pace(hp_stream_id id, bool on);
uint32_t hp_stream_line_lost(hp_stream_id id);
/* Bytes handed to the firmware by read() since power-on (tests of bounded work). */
uint64_t hp_stream_rx_taken(hp_stream_id id);

/* ---- SPI ---------------------------------------------------------------- */

/* The device on the IMU bus: called for each transfer with chip select
 * asserted throughout; tx is never NULL, rx never NULL (the port supplies a
 * scratch buffer when the driver passed NULL). Return 0, or negative to
 * make the transfer fail with HAL_ERR_BUS. NULL detaches. */
typedef int (*hp_spi_xfer_cb)(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n);
void hp_spi_attach(hp_spi_xfer_cb xfer, void *ctx);
uint32_t hp_spi_transfers(void);

/* ---- GPIO ---------------------------------------------------------------- */

typedef void (*hp_gpio_write_cb)(void *ctx, hal_pin pin, bool high, uint64_t t_us);
typedef bool (*hp_gpio_read_cb)(void *ctx, hal_pin pin, uint64_t t_us);
/* Either callback may be NULL. */
void hp_gpio_attach(hal_pin pin, hp_gpio_write_cb on_write, hp_gpio_read_cb on_read, void *ctx);
void hp_gpio_set_input(hal_pin pin, bool high);
bool hp_gpio_output(hal_pin pin); /* level last written by the firmware */

/* ---- edges ---------------------------------------------------------------- */

/* Queues an edge as the capture ISR would; false (and an overrun) if full. */
bool hp_edge_push(hal_edges_id id, uint32_t t_us, bool rising);
size_t hp_edges_pending(hal_edges_id id);

/* ---- ADC ------------------------------------------------------------------ */

/* Sets the voltage at the pin (clamped to 0..HP_ADC_VREF_MV); the HAL
 * returns it quantised to 12 bits. */
void hp_adc_set_mv(hal_adc_ch ch, uint32_t mv);

/* ---- PWM ------------------------------------------------------------------ */

typedef void (*hp_pwm_write_cb)(void *ctx, uint8_t channel, uint16_t pulse_us, uint64_t t_us);
void hp_pwm_attach(hp_pwm_write_cb on_write, void *ctx);
uint16_t hp_pwm_pulse(uint8_t channel);  /* 0 until written, and after a reset */
uint16_t hp_pwm_rate(uint8_t group);     /* 0 until set, and after a reset */
uint64_t hp_pwm_write_time(uint8_t channel); /* board time of the last write */
uint32_t hp_pwm_writes(uint8_t channel);

/* ---- CAN ------------------------------------------------------------------ */

bool hp_can_inject(const hal_can_frame *f); /* false if the receive queue is full */
bool hp_can_drain(hal_can_frame *f);        /* false if no frame has finished sending */
uint32_t hp_can_frame_time_us(uint8_t len); /* time on the wire of one frame */
void hp_can_model_mailboxes(bool on);       /* see the header comment; off at power-on */

/* ---- watchdog, identity, flash, noinit --------------------------------------- */

bool hp_watchdog_running(void);
uint32_t hp_watchdog_timeout_ms(void);
uint64_t hp_watchdog_deadline_us(void);
void hp_set_board_serial(uint32_t serial);
/* The flash buffer (HP_FLASH_SIZE bytes). */
uint8_t *hp_flash(void);
/* Erases the flash and copies an image to its start; false if too large. */
bool hp_flash_load(const uint8_t *img, size_t n);
uint32_t hp_irq_depth(void);

#endif /* HOST_PORT_H */
