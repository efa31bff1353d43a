/*
 * The hardware abstraction layer: everything a port must provide.
 *
 * board/core and board/drivers call only what is declared here. Two ports
 * implement it: board/port/stm32f405 (registers) and board/port/host
 * (virtual peripherals for the C unit tests and the emulator). A new port
 * copies board/port/template and fills in every function, one by one.
 *
 * Rules for implementations:
 *  - interrupt handlers only move data (into the rings and event queues
 *    below); decisions are made by the core in app_poll();
 *  - no function here blocks for longer than its own transfer (SPI) or the
 *    microseconds it is asked to wait (hal_delay_us);
 *  - every wait on a hardware flag has a timeout.
 */
#ifndef HAL_H
#define HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal_pins.h" /* generated from hardware/pinmap.toml */

/* ---- time ------------------------------------------------------------ */

/* Free-running microsecond clock since reset; wraps (u32) or never (u64). */
uint32_t hal_time_us(void);
uint64_t hal_time_us64(void);
/* Busy-wait; only for the few-microsecond waits of bit-banged buses. */
void hal_delay_us(uint32_t us);
/* Idle until board time deadline_us or any interrupt/event, whichever is first; may return at once. */
void hal_wait_until(uint64_t deadline_us);

/* ---- critical sections ---------------------------------------------- */

uint32_t hal_irq_save(void);
void hal_irq_restore(uint32_t state);

/* ---- byte streams (UARTs) ------------------------------------------- */
/*
 * A stream is a UART behind an ISR-filled receive ring and an ISR-drained
 * transmit ring. Drivers get a stream handle injected, so a test can hand
 * them any byte source.
 */
typedef enum {
    HAL_PARITY_NONE = 0,
    HAL_PARITY_EVEN = 1,
} hal_parity;

typedef struct hal_stream hal_stream;
struct hal_stream {
    /* Copies up to max received bytes out of the ring; returns the count. */
    size_t (*read)(const hal_stream *s, uint8_t *dst, size_t max);
    /* Queues up to len bytes for sending; returns how many were accepted. */
    size_t (*write)(const hal_stream *s, const uint8_t *src, size_t len);
    /* Bytes that write() would accept right now. */
    size_t (*tx_free)(const hal_stream *s);
    /* Changes the line settings (GPS baud switch, S.BUS 100000 8E2). */
    void (*configure)(const hal_stream *s, uint32_t baud, hal_parity parity, uint8_t stop_bits);
    void *ctx;
};

/* Bytes dropped because a receive ring was full, since reset. */
uint32_t hal_stream_rx_overruns(const hal_stream *s);

const hal_stream *hal_stream_host(void);  /* USART1: host link, ROM bootloader port */
const hal_stream *hal_stream_gps(void);   /* u-blox receiver */
const hal_stream *hal_stream_sonar(void); /* MaxBotix serial output (RS232-level inverted -> TTL) */
const hal_stream *hal_stream_rc(void);    /* S.BUS (inverted by hardware) */

/* ---- SPI --------------------------------------------------------------- */

typedef struct hal_spi_dev hal_spi_dev;
struct hal_spi_dev {
    /* Full-duplex transfer of n bytes with chip select asserted throughout.
     * rx may be NULL. Returns 0, or a negative hal_err. */
    int (*xfer)(const hal_spi_dev *d, const uint8_t *tx, uint8_t *rx, size_t n);
    void *ctx;
};

const hal_spi_dev *hal_spi_imu(void);

/* ---- GPIO and edge events --------------------------------------------- */

void hal_gpio_write(hal_pin pin, bool high);
bool hal_gpio_read(hal_pin pin);

/* An edge captured by a timer or EXTI with its time, queued by the ISR. */
typedef struct {
    uint32_t t_us;
    uint8_t rising; /* 1 rising, 0 falling */
} hal_edge;

typedef enum {
    HAL_EDGES_IMU_DRDY = 0, /* IMU data-ready (rising) */
    HAL_EDGES_RPM0,         /* rotor 0 tachometer pulses */
    HAL_EDGES_RPM1,
    HAL_EDGES_SONAR_PW,     /* sonar pulse-width output, both edges */
    HAL_EDGES_PPM,          /* PPM receiver, rising edges */
    HAL_EDGES_COUNT
} hal_edges_id;

/* Pops up to max queued edges; returns the count. */
size_t hal_edges_read(hal_edges_id id, hal_edge *dst, size_t max);
/* Edges dropped because the queue was full, since reset. */
uint32_t hal_edges_overruns(hal_edges_id id);

/* ---- PWM outputs ------------------------------------------------------ */

#ifndef CFG_PWM_CHANNELS
#define CFG_PWM_CHANNELS 8
#endif
#ifndef CFG_PWM_GROUPS
#define CFG_PWM_GROUPS 2 /* channels 0-3: group 0, 4-7: group 1 */
#endif

/* Sets a group's frame rate; returns 0 or a negative hal_err. */
int hal_pwm_set_rate(uint8_t group, uint16_t rate_hz);
/* Sets a channel's pulse width, effective from the next timer update. */
void hal_pwm_write(uint8_t channel, uint16_t pulse_us);
/* The pulse width the timer is driving now (compare register read back). */
uint16_t hal_pwm_read(uint8_t channel);

/* ---- ADC --------------------------------------------------------------- */

typedef enum {
    HAL_ADC_BATTERY_V = 0, /* through the voltage divider */
    HAL_ADC_BATTERY_I,     /* current sensor output */
    HAL_ADC_COUNT
} hal_adc_ch;

/* Latest 12-bit conversion (continuous scan); millivolts at the pin. */
uint16_t hal_adc_read_mv(hal_adc_ch ch);

/* ---- CAN (bxCAN, classic) ---------------------------------------------- */

typedef struct {
    uint32_t id;
    uint8_t len;
    uint8_t data[8];
} hal_can_frame;

bool hal_can_send(const hal_can_frame *f); /* false if the mailbox queue is full */
bool hal_can_recv(hal_can_frame *f);       /* false if nothing is queued */

/* ---- watchdog, reset, identity, image ----------------------------------- */

typedef enum {
    HAL_RESET_POWER_ON = 0,
    HAL_RESET_WATCHDOG = 1,
    HAL_RESET_SOFTWARE = 2,
    HAL_RESET_BROWNOUT = 3,
    HAL_RESET_PIN = 4,
    HAL_RESET_BOOTLOADER_RETURN = 5,
    HAL_RESET_UNKNOWN = 6,
} hal_reset_cause; /* same numbers as the catalogue's reset_cause */

void hal_watchdog_start(uint32_t timeout_ms);
void hal_watchdog_kick(void);
hal_reset_cause hal_reset_cause_get(void);
void hal_reboot(void);                /* does not return */
void hal_reboot_to_bootloader(void);  /* does not return: ROM system memory */
uint32_t hal_board_serial(void);      /* from the chip's unique id */

/* The running image as stored in flash (header first), for the self-check. */
const uint8_t *hal_image_base(void);
uint32_t hal_image_max_size(void);

/* A few words that survive a reset (not zeroed by startup), for the
 * assertion record and the reset reason. */
uint32_t *hal_noinit_words(size_t *count);

/* ---- errors -------------------------------------------------------------- */

typedef enum {
    HAL_OK = 0,
    HAL_ERR_TIMEOUT = -1,
    HAL_ERR_BUS = -2,
    HAL_ERR_ARG = -3,
    HAL_ERR_ABSENT = -4,
} hal_err;

#endif /* HAL_H */
