#include "uart_wire.h"

/* Each queued byte's completion time is implicit: the wire sends back to
 * back from t_start_ns, so byte k of the queue completes at
 * t_start_ns + (k + 1) * byte_ns. We keep the completion time of the head
 * byte explicitly instead, which survives baud changes. */

static uint64_t byte_ns(const uart_wire *w) { return (uint64_t)w->bits_per_byte * 1000000000ull / w->baud; }

void uart_wire_init(uart_wire *w, uint32_t baud, uint8_t bits_per_byte)
{
    w->head = w->tail = 0;
    w->t_next_free_ns = 0;
    w->baud = baud ? baud : 9600u;
    w->bits_per_byte = bits_per_byte ? bits_per_byte : 10u;
    w->dropped = 0;
}

size_t uart_wire_pending(const uart_wire *w) { return (size_t)(w->head - w->tail); }

void uart_wire_clear(uart_wire *w)
{
    w->tail = w->head;
}

void uart_wire_send(uart_wire *w, uint64_t now_us, const uint8_t *src, size_t n)
{
    uint64_t now_ns = now_us * 1000ull;
    if (uart_wire_pending(w) == 0 && w->t_next_free_ns < now_ns) {
        w->t_next_free_ns = now_ns; /* the line was idle: start now */
    }
    for (size_t i = 0; i < n; i++) {
        if (uart_wire_pending(w) >= SIM_UART_WIRE_SIZE) {
            w->dropped += (uint32_t)(n - i);
            return;
        }
        w->buf[w->head % SIM_UART_WIRE_SIZE] = src[i];
        w->head++;
    }
}

size_t uart_wire_due(uart_wire *w, uint64_t now_us, uint8_t *dst, size_t max)
{
    uint64_t now_ns = now_us * 1000ull;
    size_t k = 0;
    if (uart_wire_pending(w) == 0) {
        /* an idle wire (most passes): no byte time needed, so no division */
        if (w->t_next_free_ns < now_ns) {
            w->t_next_free_ns = now_ns;
        }
        return 0;
    }
    uint64_t bn = byte_ns(w);
    while (k < max && uart_wire_pending(w) > 0 && w->t_next_free_ns + bn <= now_ns) {
        dst[k++] = w->buf[w->tail % SIM_UART_WIRE_SIZE];
        w->tail++;
        w->t_next_free_ns += bn;
    }
    return k;
}
