/*
 * GPIO set-up from the generated pad table (pins_gen.c), logical GPIO
 * access, the IMU data-ready EXTI, and the edge queues every capture ISR
 * feeds. GPIO registers: RM0090 8.4; EXTI: RM0090 12.2-12.3.
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#ifndef CFG_EDGE_QUEUE
#define CFG_EDGE_QUEUE 32u /* per source; a power of two */
#endif
_Static_assert((CFG_EDGE_QUEUE & (CFG_EDGE_QUEUE - 1u)) == 0u, "CFG_EDGE_QUEUE: power of two");

typedef struct {
    hal_edge buf[CFG_EDGE_QUEUE];
    volatile uint32_t head; /* written by the ISR only */
    volatile uint32_t tail; /* written by the main loop only */
    volatile uint32_t overruns;
} edge_queue;

static edge_queue edges[HAL_EDGES_COUNT];

/* QEMU's netduinoplus2 has no GPIO model (every register reads 0). There a
 * pad reads what an unconnected pin reads on silicon: its pull resistor's
 * level (an output: what was last written). Without this an absent HX711
 * (DOUT pulled up = never ready) would read as always ready with value 0. */
static bool gpio_unmodelled;
static uint16_t out_shadow; /* bit per hal_pin: last level written */

static void set2(volatile uint32_t *reg, uint32_t pin, uint32_t value)
{
    *reg = (*reg & ~(3u << (2u * pin))) | ((value & 3u) << (2u * pin));
}

static void configure(const port_pin *p)
{
    uint32_t port = p->port;
    uint32_t pin = p->pin;
    RCC_AHB1ENR |= 1u << port;
    (void)RCC_AHB1ENR; /* RM0090 7.3.10: a read-back delays the first GPIO access */
    set2(&GPIO_PUPDR(port), pin, p->pull);
    set2(&GPIO_OSPEEDR(port), pin, p->speed);
    GPIO_OTYPER(port) &= ~(1u << pin); /* push-pull everywhere */
    switch (p->mode) {
    case PORT_PIN_OUTPUT:
        GPIO_BSRR(port) = p->init ? (1u << pin) : (1u << (pin + 16u));
        set2(&GPIO_MODER(port), pin, GPIO_MODE_OUTPUT);
        break;
    case PORT_PIN_AF: {
        volatile uint32_t *afr = pin < 8u ? &GPIO_AFRL(port) : &GPIO_AFRH(port);
        uint32_t shift = 4u * (pin % 8u);
        *afr = (*afr & ~(0xFu << shift)) | ((uint32_t)p->af << shift);
        set2(&GPIO_MODER(port), pin, GPIO_MODE_AF);
        break;
    }
    case PORT_PIN_ANALOG:
        set2(&GPIO_MODER(port), pin, GPIO_MODE_ANALOG);
        break;
    default: /* input, exti */
        set2(&GPIO_MODER(port), pin, GPIO_MODE_INPUT);
        break;
    }
}

void port_gpio_init(void)
{
    for (size_t i = 0; i < port_pins_count; i++) {
        configure(&port_pins[i]);
    }
    /* PA9 (HOST_TX) was just set to alternate function: silicon reads it back. */
    gpio_unmodelled = ((GPIO_MODER(PIN_HOST_TX_PORT) >> (2u * PIN_HOST_TX_PIN)) & 3u) != GPIO_MODE_AF;
    for (unsigned p = 0; p < HAL_PIN_COUNT; p++) {
        if (port_hal_pins[p].init) {
            out_shadow |= (uint16_t)(1u << p);
        }
    }
}

void hal_gpio_write(hal_pin pin, bool high)
{
    if ((unsigned)pin >= HAL_PIN_COUNT) {
        return;
    }
    const port_pin *p = &port_hal_pins[pin];
    GPIO_BSRR(p->port) = high ? (1u << p->pin) : (1u << (p->pin + 16u)); /* atomic, 8.4.7 */
    uint32_t s = hal_irq_save();
    out_shadow = high ? (uint16_t)(out_shadow | (1u << pin)) : (uint16_t)(out_shadow & ~(1u << pin));
    hal_irq_restore(s);
}

bool hal_gpio_read(hal_pin pin)
{
    if ((unsigned)pin >= HAL_PIN_COUNT) {
        return false;
    }
    const port_pin *p = &port_hal_pins[pin];
    if (p->mode == PORT_PIN_OUTPUT) {
        return gpio_unmodelled ? ((out_shadow >> pin) & 1u) != 0u : ((GPIO_ODR(p->port) >> p->pin) & 1u) != 0u;
    }
    if (gpio_unmodelled) {
        return p->pull == 1u; /* GPIOx_PUPDR 01 = pull-up */
    }
    return ((GPIO_IDR(p->port) >> p->pin) & 1u) != 0u;
}

/* ---- edge queues: single producer (one ISR), single consumer (the loop) ---- */

void port_edge_push(hal_edges_id id, uint32_t t_us, uint8_t rising)
{
    port_wake = 1u;
    edge_queue *q = &edges[id];
    uint32_t head = q->head;
    if (head - q->tail >= CFG_EDGE_QUEUE) {
        q->overruns = q->overruns + 1u;
        return;
    }
    q->buf[head % CFG_EDGE_QUEUE] = (hal_edge){.t_us = t_us, .rising = rising};
    __asm volatile("dmb" ::: "memory");
    q->head = head + 1u;
}

void port_edge_lost(hal_edges_id id)
{
    edges[id].overruns = edges[id].overruns + 1u;
}

size_t hal_edges_read(hal_edges_id id, hal_edge *dst, size_t max)
{
    if ((unsigned)id >= HAL_EDGES_COUNT || dst == NULL) {
        return 0;
    }
    edge_queue *q = &edges[id];
    uint32_t tail = q->tail;
    uint32_t head = q->head;
    size_t n = 0;
    while (tail != head && n < max) {
        dst[n++] = q->buf[tail % CFG_EDGE_QUEUE];
        tail++;
    }
    __asm volatile("dmb" ::: "memory");
    q->tail = tail;
    return n;
}

uint32_t hal_edges_overruns(hal_edges_id id)
{
    return (unsigned)id < HAL_EDGES_COUNT ? edges[id].overruns : 0u;
}

/* ---- IMU data-ready on EXTI (line = pin number, port chosen in SYSCFG) ---- */

_Static_assert(PIN_IMU_DRDY_PIN == 4u, "IMU_DRDY must stay on EXTI line 4 (its own IRQ)");

void EXTI4_IRQHandler(void)
{
    EXTI_PR = 1u << PIN_IMU_DRDY_PIN; /* rc_w1 (12.3.6) */
    uint8_t rising = 1u;
    if (PIN_IMU_DRDY_EDGE == 3u) { /* both edges: the level now tells which */
        rising = (uint8_t)((GPIO_IDR(PIN_IMU_DRDY_PORT) >> PIN_IMU_DRDY_PIN) & 1u);
    } else if (PIN_IMU_DRDY_EDGE == 2u) {
        rising = 0u;
    }
    port_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), rising);
}

void port_exti_init(void)
{
    uint32_t line = PIN_IMU_DRDY_PIN;
    RCC_APB2ENR |= RCC_APB2ENR_SYSCFGEN;
    (void)RCC_APB2ENR;
    volatile uint32_t *cr = &SYSCFG_EXTICR(line / 4u); /* RM0090 9.2.3: 4 bits per line */
    uint32_t shift = 4u * (line % 4u);
    *cr = (*cr & ~(0xFu << shift)) | (PIN_IMU_DRDY_PORT << shift);
    if ((PIN_IMU_DRDY_EDGE & 1u) != 0u) {
        EXTI_RTSR |= 1u << line;
    } else {
        EXTI_RTSR &= ~(1u << line);
    }
    if ((PIN_IMU_DRDY_EDGE & 2u) != 0u) {
        EXTI_FTSR |= 1u << line;
    } else {
        EXTI_FTSR &= ~(1u << line);
    }
    EXTI_PR = 1u << line;
    EXTI_IMR |= 1u << line;
    port_irq_enable(IRQ_EXTI4, PORT_PRIO_EDGES);
}

bool port_gpio_unmodelled(void)
{
    return gpio_unmodelled;
}
