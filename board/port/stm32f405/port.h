/* Internals shared by the STM32F405 port's files (not part of the HAL). */
#ifndef STM32F405_PORT_H
#define STM32F405_PORT_H

#include <stdbool.h>
#include <stdint.h>

#include "hal.h"

/* Where the system clock came from (port_clock_init). */
typedef enum {
    PORT_CLOCK_HSE_PLL = 0,   /* HSE 8 MHz -> PLL -> 168 MHz: the design point */
    PORT_CLOCK_HSI = 1,       /* HSE or PLL did not come up: HSI 16 MHz, everything slower */
    PORT_CLOCK_UNMODELLED = 2 /* the RCC answers nothing (QEMU): rates from SYST_CALIB */
} port_clock_source;

typedef struct {
    port_clock_source source;
    uint32_t hclk_hz;     /* core, AHB, SysTick */
    uint32_t pclk1_hz;    /* APB1: USART2, UART5, CAN1, TIM2-5 (x2 if prescaled) */
    uint32_t pclk2_hz;    /* APB2: USART1, USART6, SPI1, ADC1 */
    uint32_t tim_apb1_hz; /* clock of TIM2-5 (RM0090 7.2: x2 when APB1 prescaler > 1) */
    uint8_t hse_failed;   /* HSERDY never came */
    uint8_t pll_failed;   /* PLLRDY never came */
} port_clocks;

/* Interrupt priorities (0 = most urgent; 4 bits, RM0090 10.1.1). Edge
 * timestamps first, then the scheduler tick, then the host link. */
enum {
    PORT_PRIO_EDGES = 1,  /* EXTI (IMU data-ready), TIM2/TIM5 capture */
    PORT_PRIO_SYSTICK = 2,
    PORT_PRIO_HOST = 3,   /* USART1 */
    PORT_PRIO_UART = 4,   /* GPS, sonar, RC */
    PORT_PRIO_CAN = 5,
};

void port_board_init(void); /* everything below, in order */

void port_clock_init(void);
const port_clocks *port_clock(void);
const char *port_clock_name(port_clock_source s);

void port_time_init(void);
void port_gpio_init(void);
void port_exti_init(void);
void port_uart_init(void);
void port_spi_init(void);
void port_pwm_init(void);
void port_capture_init(void);
void port_adc_init(void);
bool port_can_init(void); /* false if bxCAN never left initialisation (no transceiver, QEMU) */
bool port_can_present(void);
bool port_gpio_unmodelled(void); /* true on QEMU: see gpio.c */
void port_system_init(void);

void port_irq_enable(uint32_t irq, uint32_t prio);
void port_edge_push(hal_edges_id id, uint32_t t_us, uint8_t rising); /* ISR side */
/* Set by every ISR that brings input (a received byte, an edge, a CAN
 * frame); hal_wait_until sleeps until it is set or its deadline passes. */
extern volatile uint32_t port_wake;
void port_edge_lost(hal_edges_id id); /* ISR side: the hardware dropped an edge */

/* Spins until (REG & mask) == want or about `us` microseconds pass, counted
 * in loop iterations so it works before SysTick runs. Returns true on match. */
bool port_wait(volatile uint32_t *reg, uint32_t mask, uint32_t want, uint32_t us);

/* A short text the port wants the user to see (clock fallback, CAN absent);
 * empty when all is nominal. */
const char *port_boot_note(void);

#endif
