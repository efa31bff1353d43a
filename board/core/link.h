/*
 * The host links: the USART byte stream (hal_stream_host) and CAN (classic
 * frames of 1-8 bytes of the same encoded stream, id 0x7A0 host to board,
 * 0x7A1 board to host; SPEC.md section 5), each with its own proto-c
 * decoder and its own board-to-host sequence number.
 *
 * Receiving is bounded per main-loop pass: at most CFG_LINK_RX_BUDGET bytes
 * from the USART and CFG_LINK_CAN_RX_BUDGET CAN frames, so a flood of
 * frames cannot starve the loop (the rest waits in the rings; what does
 * not fit there is counted by the port as rx overruns).
 *
 * Sending never waits, and replies (ACK, NACK, HELLO, TIMESYNC, TEXT) go out
 * ahead of queued telemetry:
 *  - USART: a reply is written straight into the UART's transmit ring.
 *    Telemetry waits in a core queue (CFG_LINK_TLM_BUF bytes, unencoded)
 *    and enters the ring only while the ring holds at most
 *    CFG_LINK_UART_TLM_QUEUE bytes (160 B = 1.74 ms at 921600 baud), so a
 *    reply waits behind at most that much. Its sequence number is taken
 *    when it enters the ring, so the wire order is the sequence order. The
 *    queue absorbs the bursts of a pass (every stream due at once); when
 *    the line cannot carry the configured rates the queue fills and new
 *    telemetry is dropped and counted (tlm_dropped), its sequence number
 *    spent, so the host sees the loss as a gap.
 *  - CAN: one byte ring; telemetry queues at most CFG_LINK_CAN_TLM_QUEUE
 *    bytes in it and leaves CFG_LINK_TX_RESERVE bytes free for replies.
 * A reply that does not fit is dropped and counted too (reply_dropped);
 * tx_dropped is the sum.
 */
#ifndef LINK_H
#define LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "proto_frame.h"

typedef enum {
    LINK_UART = 0,
    LINK_CAN = 1,
    LINK_COUNT
} link_id;

typedef enum {
    LINK_REPLY = 0, /* ACK, NACK, HELLO, TIMESYNC, TEXT: may use the reserve */
    LINK_TLM = 1,   /* telemetry: leaves the reserve free */
} link_class;

/* Called for every non-empty frame judged by a decoder (messages and
 * errors alike), with the board time of its delimiter's processing. */
typedef void (*link_frame_cb)(link_id from, const proto_rx_event *ev, uint64_t t_us);

typedef struct {
    uint32_t frames_ok;
    uint32_t crc_errors;    /* CRC and WRONG_VERSION */
    uint32_t seq_gaps;
    uint32_t decode_errors; /* COBS, TOO_SHORT, OVERSIZE, UNKNOWN_ID, BAD_LENGTH */
    uint32_t rx_overruns;   /* USART ring overruns */
    uint32_t tx_dropped;    /* tlm_dropped + reply_dropped (STATUS.tx_dropped) */
    uint32_t tlm_dropped;   /* telemetry not sent: queue full */
    uint32_t reply_dropped; /* replies not sent: transmit ring full */
    uint32_t can_tx_frames;
    uint32_t wrong_version;
} link_counters;

void link_init(void);
/* Starts a pass: the budgets (CFG_LINK_RX_BUDGET bytes, CFG_LINK_CAN_RX_BUDGET
 * frames) are for the whole pass, however often link_poll() runs in it. */
void link_pass_begin(void);
/* Drains both links within what is left of the pass's budgets; returns the
 * bytes taken. */
size_t link_poll(link_frame_cb cb);
/* Sends one message on a link. Returns false (and counts tx_dropped) if it
 * did not fit. The sequence number advances either way, so the host counts
 * a dropped frame as a gap. */
bool link_send(link_id to, link_class cls, uint8_t id, const uint8_t *payload, size_t n);
/* Telemetry to every active link (USART always; CAN once a valid frame came
 * over CAN). */
void link_send_tlm(uint8_t id, const uint8_t *payload, size_t n);
/* Moves queued telemetry into the USART ring (within its bound) and queued
 * CAN bytes into CAN frames while mailboxes are free. */
void link_flush(void);
/* A reboot is pending: queued telemetry is discarded (never encoded, so no
 * sequence number is spent) and no more is taken until link_init, so only
 * the replies already in the ring stand between the ACK and the reset. */
void link_tlm_stop(void);
/* True when nothing is left to send (USART ring back to its full free size,
 * no telemetry queued, CAN ring empty). */
bool link_tx_idle(void);
/* Telemetry or CAN bytes queued in the core, waiting for room in the
 * USART ring or the CAN mailboxes (the main loop must not idle on them). */
bool link_tx_backlog(void);
bool link_active(link_id l);
/* Board time of the last valid frame on a link (0 if none). */
uint64_t link_last_valid_us(link_id l);
void link_counters_get(link_counters *c);
/* Frames handed to link_send since init (sent or dropped). */
uint32_t link_tx_frames(void);

#endif /* LINK_H */
