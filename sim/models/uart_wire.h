/*
 * Byte timing of a model's serial output: bytes a device model emits are
 * queued with the time their stop bit ends on the wire (start + data +
 * parity + stop bits at the device's baud), and the engine hands them to
 * the firmware's receive ring when board time reaches that moment.
 */
#ifndef SIM_UART_WIRE_H
#define SIM_UART_WIRE_H

#include <stddef.h>
#include <stdint.h>

#ifndef SIM_UART_WIRE_SIZE
#define SIM_UART_WIRE_SIZE 4096u
#endif

typedef struct {
    uint8_t buf[SIM_UART_WIRE_SIZE];
    uint32_t head, tail;      /* free-running indices */
    uint64_t t_next_free_ns;
    uint32_t baud;
    uint8_t bits_per_byte;    /* 10 for 8N1, 12 for 8E2 */
    uint32_t dropped;         /* bytes the queue could not hold */
} uart_wire;

void uart_wire_init(uart_wire *w, uint32_t baud, uint8_t bits_per_byte);
/* Queues n bytes whose first start bit begins no earlier than now_us. */
void uart_wire_send(uart_wire *w, uint64_t now_us, const uint8_t *src, size_t n);
/* Pops the bytes fully received by now_us; returns the count. */
size_t uart_wire_due(uart_wire *w, uint64_t now_us, uint8_t *dst, size_t max);
/* Bytes still queued. */
size_t uart_wire_pending(const uart_wire *w);
void uart_wire_clear(uart_wire *w);

#endif
