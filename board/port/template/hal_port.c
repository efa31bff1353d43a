/*
 * Port template: every function board/hal/hal.h asks a port for, one comment
 * line each saying what it must do. Copy this directory to board/port/<chip>,
 * fill in each body for your chip, delete the #error, and add a main() that
 * brings the chip up and runs app_init() once, then app_poll() forever (see
 * board/port/stm32f405/main.c). The bodies below are what a port answers
 * for hardware it does not have: nothing received, nothing present.
 *
 * tests/qemu/test_image.py compiles this file with PORT_TEMPLATE_CHECK and
 * checks it defines every hal.h function, so the template follows hal.h.
 */
#ifndef PORT_TEMPLATE_CHECK
#error "board/port/template is a template: copy it to board/port/<chip> and implement it"
#endif

#include "hal.h"

/* ---- time ---- */
/* Microseconds since reset from a free-running counter (SysTick, a 32-bit timer). */
uint32_t hal_time_us(void) { return (uint32_t)hal_time_us64(); }
/* The same clock widened to 64 bits; must never go backwards, even across wraps. */
uint64_t hal_time_us64(void) { return 0; }
/* Busy-wait at least `us` microseconds (bit-banged buses only). */
void hal_delay_us(uint32_t us) { uint64_t end = hal_time_us64() + us; while (hal_time_us64() < end) {} }
/* Sleep (WFI or the chip's equivalent) until deadline_us or any interrupt, whichever is
 * first; returning at once is always correct. Never sleep past the watchdog's period: a
 * periodic timer interrupt (the time base's tick) bounds each sleep. */
void hal_wait_until(uint64_t deadline_us) { (void)deadline_us; }

/* ---- critical sections ---- */
/* Mask interrupts, return the previous mask state (nestable). */
uint32_t hal_irq_save(void) { return 0; }
/* Restore the mask state hal_irq_save() returned. */
void hal_irq_restore(uint32_t state) { (void)state; }

/* ---- byte streams ---- */
/* Bytes dropped because a stream's receive ring was full (count in the RX ISR). */
uint32_t hal_stream_rx_overruns(const hal_stream *s) { (void)s; return 0; }
/* The host link UART (and the ROM bootloader's port, if the chip has one). */
const hal_stream *hal_stream_host(void) { return NULL; }
/* The GPS receiver's UART (9600 8N1 until the driver reconfigures it). */
const hal_stream *hal_stream_gps(void) { return NULL; }
/* The sonar's serial output (9600 8N1). */
const hal_stream *hal_stream_sonar(void) { return NULL; }
/* The RC receiver's S.BUS line (100000 8E2, already inverted by hardware). */
const hal_stream *hal_stream_rc(void) { return NULL; }

/* ---- SPI ---- */
/* The IMU's SPI device: mode 3, <= 10 MHz, chip select held for the whole xfer. */
const hal_spi_dev *hal_spi_imu(void) { return NULL; }

/* ---- GPIO and edges ---- */
/* Drive a logical output pin (hal_pins.h, generated from hardware/pinmap.toml). */
void hal_gpio_write(hal_pin pin, bool high) { (void)pin; (void)high; }
/* Read a logical pin; an output reads back its driven level. */
bool hal_gpio_read(hal_pin pin) { (void)pin; return false; }
/* Pop up to max edges the capture/EXTI ISRs queued for source id, oldest first. */
size_t hal_edges_read(hal_edges_id id, hal_edge *dst, size_t max) { (void)id; (void)dst; (void)max; return 0; }
/* Edges lost because a queue was full or the hardware overcaptured. */
uint32_t hal_edges_overruns(hal_edges_id id) { (void)id; return 0; }

/* ---- PWM ---- */
/* Set a rate group's frame rate (all its channels share one timer); HAL_ERR_ARG if impossible. */
int hal_pwm_set_rate(uint8_t group, uint16_t rate_hz) { (void)group; (void)rate_hz; return HAL_ERR_ABSENT; }
/* Set a channel's pulse width in us, taking effect at the next frame (preload). */
void hal_pwm_write(uint8_t channel, uint16_t pulse_us) { (void)channel; (void)pulse_us; }
/* The pulse width the hardware drives now (compare register read back). */
uint16_t hal_pwm_read(uint8_t channel) { (void)channel; return 0; }

/* ---- ADC ---- */
/* The latest conversion of a channel in millivolts at the pin; never waits. */
uint16_t hal_adc_read_mv(hal_adc_ch ch) { (void)ch; return 0; }

/* ---- CAN ---- */
/* Queue a classic frame; false if no mailbox is free or the controller is absent. */
bool hal_can_send(const hal_can_frame *f) { (void)f; return false; }
/* Pop a received frame (queued by the RX ISR); false if none. */
bool hal_can_recv(hal_can_frame *f) { (void)f; return false; }

/* ---- watchdog, reset, identity, image ---- */
/* Start the independent watchdog with about this timeout; it cannot be stopped. */
void hal_watchdog_start(uint32_t timeout_ms) { (void)timeout_ms; }
/* Reload the watchdog (called once per healthy main-loop pass). */
void hal_watchdog_kick(void) {}
/* Why the chip last reset, read once at start from the reset flags. */
hal_reset_cause hal_reset_cause_get(void) { return HAL_RESET_UNKNOWN; }
/* Reset the chip now; never returns. */
void hal_reboot(void) { for (;;) {} }
/* Reset into the chip's ROM bootloader (via a no-init flag checked at reset); never returns. */
void hal_reboot_to_bootloader(void) { for (;;) {} }
/* A 32-bit serial number derived from the chip's unique id (0 if it has none). */
uint32_t hal_board_serial(void) { return 0; }
/* Address of the running image in flash, header at +0x200 (protocol/IMAGE.md). */
const uint8_t *hal_image_base(void) { return NULL; }
/* Bytes of flash the image may occupy. */
uint32_t hal_image_max_size(void) { return 0; }
/* Words that startup leaves untouched across a reset (a .noinit section). */
uint32_t *hal_noinit_words(size_t *count) { if (count != NULL) { *count = 0; } return NULL; }
