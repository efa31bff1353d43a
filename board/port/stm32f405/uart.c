/*
 * Interrupt-driven U(S)ARTs behind single-producer/single-consumer rings
 * (RM0090 30.6; no DMA, so the same code runs on QEMU). The ISR moves bytes
 * between DR and the rings; nothing else.
 *
 *   host  USART1 (APB2) 921600 8N1   ROM bootloader port
 *   gps   USART2 (APB1)   9600 8N1   u-blox default until the driver switches
 *   sonar UART5  (APB1)   9600 8N1   MaxBotix serial
 *   rc    USART6 (APB2) 100000 8E2   S.BUS (inverted by hardware)
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#ifndef CFG_HOST_RX_RING
#define CFG_HOST_RX_RING 1024u
#endif
#ifndef CFG_HOST_TX_RING
#define CFG_HOST_TX_RING 2048u
#endif
#ifndef CFG_GPS_RX_RING
#define CFG_GPS_RX_RING 512u
#endif

typedef struct {
    uint8_t *buf;
    uint32_t size; /* power of two */
    volatile uint32_t head;
    volatile uint32_t tail;
} ring;

typedef struct {
    uint32_t base;
    uint32_t irq;
    uint8_t apb2; /* 1: clocked from PCLK2 */
    uint32_t baud;
    uint32_t old_baud; /* the rate the line runs at now (0 before the first set-up) */
    hal_parity parity;
    uint8_t stop_bits;
    ring rx;
    ring tx;
    volatile uint32_t rx_overruns; /* ring full or hardware overrun (ORE) */
} uart;

#define RING(name, n)                                                                        \
    static uint8_t name[n];                                                                  \
    _Static_assert(((n) & ((n) - 1u)) == 0u, #name ": ring size must be a power of two")

RING(host_rx, CFG_HOST_RX_RING);
RING(host_tx, CFG_HOST_TX_RING);
RING(gps_rx, CFG_GPS_RX_RING);
RING(gps_tx, 256u);
RING(sonar_rx, 64u);
RING(sonar_tx, 16u);
RING(rc_rx, 128u);
RING(rc_tx, 16u);

static uart uarts[4] = {
    {USART1_BASE, IRQ_USART1, 1, 921600u, 0u, HAL_PARITY_NONE, 1, {host_rx, sizeof host_rx, 0, 0},
     {host_tx, sizeof host_tx, 0, 0}, 0},
    {USART2_BASE, IRQ_USART2, 0, 9600u, 0u, HAL_PARITY_NONE, 1, {gps_rx, sizeof gps_rx, 0, 0},
     {gps_tx, sizeof gps_tx, 0, 0}, 0},
    {UART5_BASE, IRQ_UART5, 0, 9600u, 0u, HAL_PARITY_NONE, 1, {sonar_rx, sizeof sonar_rx, 0, 0},
     {sonar_tx, sizeof sonar_tx, 0, 0}, 0},
    {USART6_BASE, IRQ_USART6, 1, 100000u, 0u, HAL_PARITY_EVEN, 2, {rc_rx, sizeof rc_rx, 0, 0},
     {rc_tx, sizeof rc_tx, 0, 0}, 0},
};

/* Moves queued bytes into DR while the transmitter takes them (TXE), then
 * turns TXEIE off when the ring is empty. Runs in the ISR, and from the main
 * loop with interrupts masked (tx_kick), so the ring has one consumer at a
 * time. On silicon TXE drops after one byte and the ISR carries on; QEMU 7.2
 * sends synchronously, keeps TXE set and never raises the TXE interrupt, so
 * there the loop side sends everything. */
static void tx_pump(uart *u)
{
    uint32_t tail = u->tx.tail;
    while (tail != u->tx.head && (USART_SR(u->base) & USART_SR_TXE) != 0u) {
        USART_DR(u->base) = u->tx.buf[tail & (u->tx.size - 1u)];
        tail++;
    }
    u->tx.tail = tail;
    if (tail == u->tx.head) {
        USART_CR1(u->base) &= ~USART_CR1_TXEIE;
    } else {
        USART_CR1(u->base) |= USART_CR1_TXEIE;
    }
}

static void tx_kick(uart *u)
{
    uint32_t st = hal_irq_save();
    tx_pump(u);
    hal_irq_restore(st);
}

static void uart_isr(uart *u)
{
    uint32_t sr = USART_SR(u->base);
    if ((sr & (USART_SR_RXNE | USART_SR_ORE)) != 0u) {
        port_wake = 1u;
        /* Reading SR then DR clears RXNE, ORE, FE, NF, PE (30.6.1). */
        uint8_t b = (uint8_t)USART_DR(u->base);
        if ((sr & USART_SR_ORE) != 0u) {
            u->rx_overruns = u->rx_overruns + 1u;
        }
        if ((sr & USART_SR_RXNE) != 0u) {
            uint32_t head = u->rx.head;
            if (head - u->rx.tail >= u->rx.size) {
                u->rx_overruns = u->rx_overruns + 1u;
            } else {
                u->rx.buf[head & (u->rx.size - 1u)] = b;
                __asm volatile("" ::: "memory"); /* byte stored before it is published */
                u->rx.head = head + 1u;
            }
        }
    }
    if ((sr & USART_SR_TXE) != 0u && (USART_CR1(u->base) & USART_CR1_TXEIE) != 0u) {
        tx_pump(u);
    }
}

void USART1_IRQHandler(void) { uart_isr(&uarts[0]); }
void USART2_IRQHandler(void) { uart_isr(&uarts[1]); }
void UART5_IRQHandler(void) { uart_isr(&uarts[2]); }
void USART6_IRQHandler(void) { uart_isr(&uarts[3]); }

static void apply_line(uart *u)
{
    const port_clocks *c = port_clock();
    uint32_t pclk = u->apb2 ? c->pclk2_hz : c->pclk1_hz;
    uint32_t cr1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    if (u->parity == HAL_PARITY_EVEN) {
        cr1 |= USART_CR1_M | USART_CR1_PCE; /* 8 data + parity = 9-bit word (30.6.4) */
    }
    if (u->old_baud != 0u && u->tx.head == u->tx.tail) {
        /* Let the byte in the shift register finish at the old rate (TC,
         * 30.3.2): a GPS baud switch follows its last configuration byte.
         * Bounded by two characters' time. */
        (void)port_wait(&USART_SR(u->base), USART_SR_TC, USART_SR_TC, 22000000u / u->old_baud + 1u);
    }
    uint32_t s = hal_irq_save();
    USART_CR1(u->base) = 0u;
    /* 16x oversampling: BRR = fPCLK / baud, mantissa.fraction in one value (30.3.4). */
    USART_BRR(u->base) = (pclk + u->baud / 2u) / u->baud;
    USART_CR2(u->base) = u->stop_bits == 2u ? USART_CR2_STOP_2 : 0u;
    USART_CR3(u->base) = 0u;
    bool pending = u->tx.head != u->tx.tail;
    USART_CR1(u->base) = cr1 | (pending ? USART_CR1_TXEIE : 0u);
    u->old_baud = u->baud;
    hal_irq_restore(s);
}

static uart *of(const hal_stream *s)
{
    return (uart *)s->ctx;
}

static size_t s_read(const hal_stream *s, uint8_t *dst, size_t max)
{
    uart *u = of(s);
    uint32_t tail = u->rx.tail;
    uint32_t head = u->rx.head;
    size_t n = 0;
    while (tail != head && n < max) {
        dst[n++] = u->rx.buf[tail & (u->rx.size - 1u)];
        tail++;
    }
    __asm volatile("" ::: "memory");
    u->rx.tail = tail;
    return n;
}

static size_t s_tx_free(const hal_stream *s)
{
    uart *u = of(s);
    if (u->tx.head != u->tx.tail) {
        tx_kick(u);
    }
    return u->tx.size - (u->tx.head - u->tx.tail);
}

static size_t s_write(const hal_stream *s, const uint8_t *src, size_t len)
{
    uart *u = of(s);
    uint32_t head = u->tx.head;
    size_t room = u->tx.size - (head - u->tx.tail);
    size_t n = len < room ? len : room;
    for (size_t i = 0; i < n; i++) {
        u->tx.buf[(head + i) & (u->tx.size - 1u)] = src[i];
    }
    __asm volatile("dmb" ::: "memory");
    u->tx.head = head + (uint32_t)n;
    if (n > 0u) {
        tx_kick(u);
    }
    return n;
}

static void s_configure(const hal_stream *s, uint32_t baud, hal_parity parity, uint8_t stop_bits)
{
    uart *u = of(s);
    if (baud < 1200u || baud > 4000000u) {
        return; /* out of what any of our devices uses; keep the line as it is */
    }
    u->baud = baud;
    u->parity = parity == HAL_PARITY_EVEN ? HAL_PARITY_EVEN : HAL_PARITY_NONE;
    u->stop_bits = stop_bits == 2u ? 2u : 1u;
    apply_line(u);
}

static const hal_stream streams[4] = {
    {s_read, s_write, s_tx_free, s_configure, &uarts[0]},
    {s_read, s_write, s_tx_free, s_configure, &uarts[1]},
    {s_read, s_write, s_tx_free, s_configure, &uarts[2]},
    {s_read, s_write, s_tx_free, s_configure, &uarts[3]},
};

const hal_stream *hal_stream_host(void) { return &streams[0]; }
const hal_stream *hal_stream_gps(void) { return &streams[1]; }
const hal_stream *hal_stream_sonar(void) { return &streams[2]; }
const hal_stream *hal_stream_rc(void) { return &streams[3]; }

uint32_t hal_stream_rx_overruns(const hal_stream *s)
{
    return s != NULL ? of(s)->rx_overruns : 0u;
}

void port_uart_init(void)
{
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN | RCC_APB2ENR_USART6EN;
    RCC_APB1ENR |= RCC_APB1ENR_USART2EN | RCC_APB1ENR_UART5EN;
    (void)RCC_APB1ENR;
    for (size_t i = 0; i < 4u; i++) {
        apply_line(&uarts[i]);
        port_irq_enable(uarts[i].irq, i == 0u ? PORT_PRIO_HOST : PORT_PRIO_UART);
    }
}
