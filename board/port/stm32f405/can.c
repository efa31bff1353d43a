/*
 * bxCAN CAN1, classic CAN at 1 Mbit/s (RM0090 32). Transmit: the three
 * mailboxes in request order (TXFP, 32.9.2), so a stream cut into frames
 * stays in order. Receive: one filter bank accepting every standard frame
 * into FIFO 0 (32.7.4), drained by the RX0 ISR into a ring. The link layer
 * (board/core) picks its ids out of what arrives.
 *
 * If the controller never leaves initialisation mode (no transceiver, or
 * QEMU, which has no bxCAN), CAN is reported absent and send/recv return
 * false.
 */
#include "port.h"
#include "regs.h"

#ifndef CFG_CAN_RX_RING
#define CFG_CAN_RX_RING 32u
#endif
_Static_assert((CFG_CAN_RX_RING & (CFG_CAN_RX_RING - 1u)) == 0u, "CFG_CAN_RX_RING: power of two");

#define CAN_BITRATE 1000000u
#define CAN_INIT_TIMEOUT_US 2000u /* INAK follows INRQ within a few bit times (32.4.1) */
#define CAN_SYNC_TIMEOUT_US 2000u /* leaving init needs 11 recessive bits: 11 us at 1 Mbit/s */

static hal_can_frame rx_ring[CFG_CAN_RX_RING];
static volatile uint32_t rx_head, rx_tail, rx_dropped;
static bool present;

void CAN1_RX0_IRQHandler(void)
{
    port_wake = 1u;
    while ((CAN_RF0R & CAN_RF0R_FMP0_MASK) != 0u) {
        uint32_t rir = CAN_RI0R;
        uint32_t head = rx_head;
        if (head - rx_tail >= CFG_CAN_RX_RING) {
            rx_dropped = rx_dropped + 1u;
        } else {
            hal_can_frame *f = &rx_ring[head % CFG_CAN_RX_RING];
            f->id = (rir & CAN_TIR_IDE) ? (rir >> 3) : (rir >> 21);
            f->len = (uint8_t)(CAN_RDT0R & 0xFu);
            if (f->len > 8u) {
                f->len = 8u;
            }
            uint32_t lo = CAN_RDL0R;
            uint32_t hi = CAN_RDH0R;
            for (uint32_t i = 0; i < 4u; i++) {
                f->data[i] = (uint8_t)(lo >> (8u * i));
                f->data[4u + i] = (uint8_t)(hi >> (8u * i));
            }
            __asm volatile("" ::: "memory");
            rx_head = head + 1u;
        }
        CAN_RF0R = CAN_RF0R_RFOM0; /* release the FIFO slot (32.9.2) */
    }
    if ((CAN_RF0R & CAN_RF0R_FOVR0) != 0u) {
        CAN_RF0R = CAN_RF0R_FOVR0;
        rx_dropped = rx_dropped + 1u;
    }
}

bool hal_can_send(const hal_can_frame *f)
{
    if (!present || f == NULL || f->len > 8u || f->id > 0x7FFu) {
        return false;
    }
    uint32_t tsr = CAN_TSR;
    uint32_t code = (tsr >> 24) & 3u; /* CODE: next free mailbox (32.9.2) */
    if ((tsr & (CAN_TSR_TME0 << code)) == 0u) {
        return false;
    }
    uint32_t lo = 0u;
    uint32_t hi = 0u;
    for (uint32_t i = 0; i < 4u; i++) {
        lo |= (uint32_t)f->data[i] << (8u * i);
        hi |= (uint32_t)f->data[4u + i] << (8u * i);
    }
    CAN_TDTR(code) = f->len;
    CAN_TDLR(code) = lo;
    CAN_TDHR(code) = hi;
    CAN_TIR(code) = (f->id << 21) | CAN_TIR_TXRQ;
    return true;
}

bool hal_can_recv(hal_can_frame *f)
{
    uint32_t tail = rx_tail;
    if (f == NULL || tail == rx_head) {
        return false;
    }
    *f = rx_ring[tail % CFG_CAN_RX_RING];
    __asm volatile("" ::: "memory");
    rx_tail = tail + 1u;
    return true;
}

bool port_can_present(void)
{
    return present;
}

/* BTR for CAN_BITRATE (RM0090 32.7.7): the smallest prescaler giving at most
 * 25 time quanta per bit (at least 8), sample point near 87.5% (CiA 301).
 * 42 MHz APB1: /3, 14 tq = 1 + 11 + 2 (85.7%); 16 MHz HSI: /1, 16 tq = 1 + 13 + 2. */
static bool timing(uint32_t pclk, uint32_t *btr)
{
    for (uint32_t brp = 1u; brp <= 1024u; brp++) {
        if (pclk % (brp * CAN_BITRATE) != 0u) {
            continue;
        }
        uint32_t ntq = pclk / (brp * CAN_BITRATE);
        if (ntq < 8u || ntq > 25u) {
            continue;
        }
        uint32_t bs2 = (ntq + 4u) / 8u; /* ~12.5% after the sample point */
        uint32_t bs1 = ntq - 1u - bs2;
        if (bs1 > 16u || bs2 < 1u || bs2 > 8u) {
            continue;
        }
        *btr = (brp - 1u) | ((bs1 - 1u) << 16) | ((bs2 - 1u) << 20); /* SJW = 1 tq */
        return true;
    }
    return false;
}

bool port_can_init(void)
{
    present = false;
    uint32_t btr;
    if (!timing(port_clock()->pclk1_hz, &btr)) {
        return false;
    }
    RCC_APB1ENR |= RCC_APB1ENR_CAN1EN;
    (void)RCC_APB1ENR;
    CAN_MCR = CAN_MCR_INRQ; /* leave sleep, request initialisation */
    if (!port_wait(&CAN_MSR, CAN_MSR_INAK | CAN_MSR_SLAK, CAN_MSR_INAK, CAN_INIT_TIMEOUT_US)) {
        RCC_APB1ENR &= ~RCC_APB1ENR_CAN1EN;
        return false;
    }
    CAN_MCR = CAN_MCR_INRQ | CAN_MCR_TXFP | CAN_MCR_ABOM;
    CAN_BTR = btr;
    CAN_FMR |= CAN_FMR_FINIT; /* filter bank 0: 32-bit mask 0/0, FIFO 0 (32.7.4) */
    CAN_FA1R &= ~1u;
    CAN_FS1R |= 1u;
    CAN_FM1R &= ~1u;
    CAN_FFA1R &= ~1u;
    CAN_F0R1 = 0u;
    CAN_F0R2 = 0u;
    CAN_FA1R |= 1u;
    CAN_FMR &= ~CAN_FMR_FINIT;
    CAN_MCR &= ~CAN_MCR_INRQ;
    if (!port_wait(&CAN_MSR, CAN_MSR_INAK, 0u, CAN_SYNC_TIMEOUT_US)) {
        CAN_MCR = CAN_MCR_INRQ;
        RCC_APB1ENR &= ~RCC_APB1ENR_CAN1EN;
        return false;
    }
    CAN_IER = CAN_IER_FMPIE0;
    port_irq_enable(IRQ_CAN1_RX0, PORT_PRIO_CAN);
    present = true;
    return true;
}
