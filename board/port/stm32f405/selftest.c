/*
 * The port self-test image's main (build/fw/selftest.elf, never part of the
 * product image): the port alone, without the core. tests/qemu uses it to
 * check the port alone, without the core:
 *  - host stream (USART1): one report line at boot, then every byte received
 *    is sent back unchanged (all 256 values; interrupt-driven rings);
 *  - GPS stream (USART2): "t=<hal_time_us64>\n" every 100 ms of board time,
 *    so a test can compare the SysTick time base with the wall clock.
 */
#include <stddef.h>
#include <stdint.h>

#include "hal.h"
#include "port.h"

static uint64_t next_tick_us;

static size_t put(char *dst, size_t n, size_t cap, const char *s)
{
    while (*s != '\0' && n < cap) {
        dst[n++] = *s++;
    }
    return n;
}

static size_t put_u(char *dst, size_t n, size_t cap, uint64_t v, unsigned base)
{
    char tmp[24];
    size_t k = 0;
    do {
        unsigned d = (unsigned)(v % base);
        tmp[k++] = (char)(d < 10u ? '0' + d : 'a' + d - 10u);
        v /= base;
    } while (v != 0u && k < sizeof tmp);
    while (k > 0u && n < cap) {
        dst[n++] = tmp[--k];
    }
    return n;
}

static void write_all(const hal_stream *s, const char *buf, size_t len)
{
    size_t done = 0;
    while (done < len) {
        done += s->write(s, (const uint8_t *)buf + done, len - done);
    }
}

static void report(void)
{
    char line[320];
    size_t cap = sizeof line - 1u;
    const port_clocks *c = port_clock();
    size_t n = put(line, 0, cap, "selftest clock_source=");
    n = put_u(line, n, cap, (uint64_t)c->source, 10);
    n = put(line, n, cap, " hse_failed=");
    n = put_u(line, n, cap, c->hse_failed, 10);
    n = put(line, n, cap, " hclk=");
    n = put_u(line, n, cap, c->hclk_hz, 10);
    n = put(line, n, cap, " reset=");
    n = put_u(line, n, cap, (uint64_t)hal_reset_cause_get(), 10);
    n = put(line, n, cap, " serial=");
    n = put_u(line, n, cap, hal_board_serial(), 16);
    n = put(line, n, cap, " can=");
    n = put_u(line, n, cap, port_can_present() ? 1u : 0u, 10);
    n = put(line, n, cap, " image=");
    n = put_u(line, n, cap, (uint64_t)(uintptr_t)hal_image_base(), 16);
    n = put(line, n, cap, " note=");
    n = put(line, n, cap, port_boot_note());
    line[n++] = '\n';
    write_all(hal_stream_host(), line, n);
    next_tick_us = hal_time_us64();
}

static void poll(void)
{
    const hal_stream *host = hal_stream_host();
    uint8_t buf[64];
    size_t room = host->tx_free(host);
    size_t n = host->read(host, buf, room < sizeof buf ? room : sizeof buf);
    if (n > 0u) {
        write_all(host, (const char *)buf, n);
    }
    uint64_t now = hal_time_us64();
    if (now >= next_tick_us) {
        next_tick_us += 100000u;
        char line[32];
        size_t k = put(line, 0, sizeof line - 1u, "t=");
        k = put_u(line, k, sizeof line - 1u, now, 10);
        line[k++] = '\n';
        const hal_stream *gps = hal_stream_gps();
        if (gps->tx_free(gps) >= k) {
            write_all(gps, line, k);
        }
    }
}

int main(void)
{
    port_board_init();
    report();
    for (;;) {
        poll();
    }
}
