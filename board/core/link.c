#include "link.h"

#include "core_cfg.h"
#include "hal.h"

typedef struct {
    proto_rx rx;
    uint8_t tx_seq;
    bool active;
    uint64_t last_valid_us;
} link_state;

_Static_assert(CFG_LINK_UART_TLM_QUEUE >= PROTO_FRAME_WIRE_SIZE(PROTO_MAXLEN_IMU_BATCH),
               "CFG_LINK_UART_TLM_QUEUE must hold the largest telemetry frame");
_Static_assert(CFG_LINK_TLM_BUF >= 2u * (2u + PROTO_MAXLEN_IMU_BATCH),
               "CFG_LINK_TLM_BUF must hold two of the largest telemetry messages");

static struct {
    link_state l[LINK_COUNT];
    uint8_t rxbuf[CFG_LINK_RX_BUDGET];
    uint8_t wire[PROTO_FRAME_MAX_WIRE];
    uint8_t can_ring[CFG_LINK_CAN_TX_RING];
    size_t can_head; /* next byte to send */
    size_t can_used;
    size_t uart_tx_cap; /* largest tx_free() seen: the ring's size */
    /* USART telemetry waiting for the UART ring, unencoded (id, length,
     * payload per message), so that its sequence number is taken when it
     * enters the ring and the wire order stays the sequence order. */
    uint8_t tlm[CFG_LINK_TLM_BUF];
    uint8_t tlm_payload[PROTO_MAX_PAYLOAD]; /* the message being encoded (static: small stack) */
    size_t tlm_head; /* oldest message */
    size_t tlm_used;
    bool tlm_stopped; /* a reboot is pending: telemetry is over */
    uint32_t tlm_dropped;
    uint32_t reply_dropped;
    uint32_t can_tx_frames;
    uint32_t tx_frames;
    size_t rx_left;   /* USART bytes this pass may still take */
    unsigned can_left; /* CAN frames this pass may still take */
} s;

void link_init(void)
{
    for (unsigned i = 0; i < LINK_COUNT; i++) {
        proto_rx_init(&s.l[i].rx);
        s.l[i].tx_seq = 0;
        s.l[i].active = false;
        s.l[i].last_valid_us = 0;
    }
    s.l[LINK_UART].active = true;
    s.can_head = 0;
    s.can_used = 0;
    s.tlm_head = 0;
    s.tlm_used = 0;
    s.tlm_stopped = false;
    s.tlm_dropped = 0;
    s.reply_dropped = 0;
    s.can_tx_frames = 0;
    s.tx_frames = 0;
    link_pass_begin();
    const hal_stream *h = hal_stream_host();
    /* A reset can cut a frame the host was half way through: a lone delimiter
     * ends that fragment (the host drops it as one bad frame), so the boot
     * HELLO that follows decodes on its own instead of merging with it
     * (SPEC 1: a sender may send a lone 0x00 at any time). */
    static const uint8_t delimiter = 0;
    (void)h->write(h, &delimiter, 1);
    s.uart_tx_cap = h->tx_free(h);
}

static void judge(link_id id, const proto_rx_event *ev, link_frame_cb cb)
{
    uint64_t t = hal_time_us64();
    switch (ev->result) {
    case PROTO_RX_MESSAGE:
    case PROTO_RX_UNKNOWN_ID:
    case PROTO_RX_BAD_LENGTH:
        s.l[id].last_valid_us = t;
        if (id == LINK_CAN)
            s.l[id].active = true;
        break;
    default:
        break;
    }
    cb(id, ev, t);
}

static void feed(link_id id, const uint8_t *p, size_t n, link_frame_cb cb)
{
    while (n > 0) {
        proto_rx_event ev;
        size_t used = proto_rx_feed(&s.l[id].rx, p, n, &ev);
        p += used;
        n -= used;
        if (ev.result != PROTO_RX_NONE)
            judge(id, &ev, cb);
    }
}

void link_pass_begin(void)
{
    s.rx_left = CFG_LINK_RX_BUDGET;
    s.can_left = CFG_LINK_CAN_RX_BUDGET;
}

size_t link_poll(link_frame_cb cb)
{
    const hal_stream *h = hal_stream_host();
    size_t n = s.rx_left ? h->read(h, s.rxbuf, s.rx_left) : 0;
    s.rx_left -= n;
    size_t taken = n;
    feed(LINK_UART, s.rxbuf, n, cb);

    hal_can_frame f;
    while (s.can_left > 0 && hal_can_recv(&f)) {
        s.can_left--;
        if (f.id != PROTO_CAN_ID_HOST_TO_BOARD || f.len > 8)
            continue;
        taken += f.len;
        feed(LINK_CAN, f.data, f.len, cb);
    }
    link_flush();
    return taken;
}

static size_t can_free(void) { return sizeof s.can_ring - s.can_used; }

static void can_put(const uint8_t *p, size_t n)
{
    size_t tail = (s.can_head + s.can_used) % sizeof s.can_ring;
    for (size_t i = 0; i < n; i++) {
        s.can_ring[tail] = p[i];
        tail = (tail + 1) % sizeof s.can_ring;
    }
    s.can_used += n;
}

/* Bytes in the USART transmit ring (not yet taken by the ISR or DMA). */
static size_t uart_queued(const hal_stream *h, size_t *space)
{
    *space = h->tx_free(h);
    if (*space > s.uart_tx_cap)
        s.uart_tx_cap = *space;
    return s.uart_tx_cap - *space;
}

static uint8_t tlm_at(size_t i) { return s.tlm[(s.tlm_head + i) % sizeof s.tlm]; }

/* Moves queued telemetry into the USART ring, oldest first, while the ring
 * with the next frame holds at most CFG_LINK_UART_TLM_QUEUE bytes, so a
 * reply written at any moment waits behind at most that much. Called on
 * every telemetry send and whenever the link is served (link_flush: each
 * link_poll and the end of each pass). */
static void uart_tlm_pump(void)
{
    const hal_stream *h = hal_stream_host();
    link_state *l = &s.l[LINK_UART];
    while (s.tlm_used > 0) {
        uint8_t id = tlm_at(0);
        size_t n = tlm_at(1);
        size_t space;
        size_t queued = uart_queued(h, &space);
        size_t len = PROTO_FRAME_WIRE_SIZE(n);
        if (queued + len > CFG_LINK_UART_TLM_QUEUE || space < len)
            return;
        for (size_t i = 0; i < n; i++)
            s.tlm_payload[i] = tlm_at(2 + i);
        s.tlm_head = (s.tlm_head + 2 + n) % sizeof s.tlm;
        s.tlm_used -= 2 + n;
        size_t w = proto_encode_frame(s.wire, sizeof s.wire, l->tx_seq, id, s.tlm_payload, n);
        l->tx_seq++;
        if (w == 0 || h->write(h, s.wire, w) != w) /* cannot happen on a sane port */
            s.tlm_dropped++;
    }
}

/* Queues one telemetry message for the USART; false (dropped, counted, its
 * sequence number spent so the host sees a gap) if the queue is full. */
static bool uart_tlm_put(uint8_t id, const uint8_t *payload, size_t n)
{
    if (s.tlm_stopped)
        return false;
    if (n > PROTO_MAX_PAYLOAD || sizeof s.tlm - s.tlm_used < 2 + n) {
        s.tlm_dropped++;
        s.l[LINK_UART].tx_seq++;
        return false;
    }
    size_t tail = (s.tlm_head + s.tlm_used) % sizeof s.tlm;
    s.tlm[tail] = id;
    s.tlm[(tail + 1) % sizeof s.tlm] = (uint8_t)n;
    for (size_t i = 0; i < n; i++)
        s.tlm[(tail + 2 + i) % sizeof s.tlm] = payload[i];
    s.tlm_used += 2 + n;
    uart_tlm_pump();
    return true;
}

void link_flush(void)
{
    uart_tlm_pump();
    while (s.can_used > 0) {
        hal_can_frame f;
        f.id = PROTO_CAN_ID_BOARD_TO_HOST;
        f.len = (uint8_t)(s.can_used < 8 ? s.can_used : 8);
        for (uint8_t i = 0; i < f.len; i++)
            f.data[i] = s.can_ring[(s.can_head + i) % sizeof s.can_ring];
        for (uint8_t i = f.len; i < 8; i++)
            f.data[i] = 0;
        if (!hal_can_send(&f))
            return;
        s.can_head = (s.can_head + f.len) % sizeof s.can_ring;
        s.can_used -= f.len;
        s.can_tx_frames++;
    }
}

static void count_drop(link_class cls)
{
    if (cls == LINK_TLM)
        s.tlm_dropped++;
    else
        s.reply_dropped++;
}

bool link_send(link_id to, link_class cls, uint8_t id, const uint8_t *payload, size_t n)
{
    link_state *l = &s.l[to];
    s.tx_frames++;
    if (to == LINK_UART && cls == LINK_TLM)
        return uart_tlm_put(id, payload, n);
    if (cls == LINK_TLM && s.tlm_stopped)
        return false;
    size_t len = proto_encode_frame(s.wire, sizeof s.wire, l->tx_seq, id, payload, n);
    l->tx_seq++;
    if (len == 0) {
        count_drop(cls);
        return false;
    }
    if (to == LINK_UART) {
        /* A reply goes straight into the ring, ahead of the telemetry still
         * waiting in the core's queue. */
        const hal_stream *h = hal_stream_host();
        size_t space;
        (void)uart_queued(h, &space);
        if (space < len || h->write(h, s.wire, len) != len) {
            count_drop(cls);
            return false;
        }
        return true;
    }
    /* Telemetry never queues more than CFG_LINK_CAN_TLM_QUEUE bytes, so a
     * reply waits behind at most that much on the slow bus. */
    size_t reserve = cls == LINK_TLM ? CFG_LINK_TX_RESERVE : 0;
    if (can_free() < len + reserve || (cls == LINK_TLM && s.can_used + len > CFG_LINK_CAN_TLM_QUEUE)) {
        count_drop(cls);
        return false;
    }
    can_put(s.wire, len);
    link_flush();
    return true;
}

void link_send_tlm(uint8_t id, const uint8_t *payload, size_t n)
{
    for (unsigned i = 0; i < LINK_COUNT; i++) {
        if (s.l[i].active)
            (void)link_send((link_id)i, LINK_TLM, id, payload, n);
    }
}

void link_tlm_stop(void)
{
    s.tlm_stopped = true;
    s.tlm_used = 0;
}

bool link_tx_idle(void)
{
    size_t space;
    size_t queued = uart_queued(hal_stream_host(), &space);
    return queued == 0 && s.tlm_used == 0 && s.can_used == 0;
}

bool link_tx_backlog(void) { return s.tlm_used != 0 || s.can_used != 0; }
bool link_active(link_id l) { return s.l[l].active; }
uint64_t link_last_valid_us(link_id l) { return s.l[l].last_valid_us; }

void link_counters_get(link_counters *c)
{
    c->frames_ok = 0;
    c->crc_errors = 0;
    c->seq_gaps = 0;
    c->decode_errors = 0;
    c->wrong_version = 0;
    for (unsigned i = 0; i < LINK_COUNT; i++) {
        const proto_rx_counters *k = &s.l[i].rx.counters;
        c->frames_ok += k->frames_ok;
        c->crc_errors += k->crc_errors + k->wrong_version;
        c->wrong_version += k->wrong_version;
        c->seq_gaps += k->seq_gaps;
        c->decode_errors += k->cobs_errors + k->too_short + k->oversize + k->unknown_id + k->bad_length;
    }
    c->rx_overruns = hal_stream_rx_overruns(hal_stream_host());
    c->tlm_dropped = s.tlm_dropped;
    c->reply_dropped = s.reply_dropped;
    c->tx_dropped = s.tlm_dropped + s.reply_dropped;
    c->can_tx_frames = s.can_tx_frames;
}

uint32_t link_tx_frames(void) { return s.tx_frames; }
