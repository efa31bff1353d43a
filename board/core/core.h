/*
 * State shared by the core's modules (app.c runs the loop, cmd.c answers
 * commands). Not part of any port's contract: ports use app.h only.
 */
#ifndef CORE_H
#define CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"
#include "img.h"
#include "link.h"

typedef struct {
    bool session_open;
    img_info img;
    hal_reset_cause reset_cause;
    uint16_t imu_odr_hz;
    /* REBOOT accepted: ACK queued, waiting for the rings to drain. */
    bool reboot_pending;
    uint8_t reboot_mode;
    uint64_t reboot_t0_us;
    bool reboot_drained;
    uint64_t reboot_drained_us;
    uint64_t boot_us;
    bool wrong_version_told; /* TEXT about another protocol version sent */
} core_state;

extern core_state core;

/* HELLO on one link. */
void core_send_hello(link_id to, uint8_t session_open);
/* TEXT to every active link. */
void core_text(uint8_t severity, const char *text);
/* Decides the outputs from the current state and writes them (app.c). */
void core_outputs_update(uint64_t now_us);

/* Small text builder for TEXT messages (no printf on the board). */
typedef struct {
    char buf[128];
    size_t n;
} core_str;
void core_str_init(core_str *s);
void core_str_add(core_str *s, const char *t);
void core_str_u32(core_str *s, uint32_t v);
void core_str_hex32(core_str *s, uint32_t v);

/* The dispatcher: every frame judged by a link decoder (cmd.c). */
void cmd_on_frame(link_id from, const proto_rx_event *ev, uint64_t t_us);

#endif /* CORE_H */
