/* RC input: S.BUS frames as a receiver sends them (and broken ones), PPM
 * pulse trains with glitches, signal states and the takeover switch. */
#include <string.h>

#include "host_port.h"
#include "rc_input.h"
#include "test_drv_util.h"

static rc_dev g_r;

/* Packs 16 channel counts into a 25-byte S.BUS frame (11 bits each, LSB first). */
static void sbus_encode(const uint16_t *ch, uint8_t flags, uint8_t end, uint8_t f[25])
{
    memset(f, 0, 25);
    f[0] = 0x0F;
    unsigned bit = 0;
    for (unsigned c = 0; c < 16; c++) {
        for (unsigned b = 0; b < 11; b++, bit++) {
            if (ch[c] & (1u << b)) {
                f[1 + bit / 8] |= (uint8_t)(1u << (bit % 8));
            }
        }
    }
    f[23] = flags;
    f[24] = end;
}

static void setup_sbus(void)
{
    hp_power_on();
    rc_cfg c = {RC_PROTO_SBUS, hp_stream(HP_STREAM_RC), HAL_EDGES_PPM, 0};
    rc_init(&g_r, &c, 0);
}

static int poll_all(void)
{
    int n = 0;
    do {
        n += rc_poll(&g_r, hal_time_us()) ? 1 : 0;
    } while (hp_stream_rx_pending(HP_STREAM_RC) > 0);
    return n;
}

static void send(const uint8_t *f, size_t n) { hp_stream_inject(HP_STREAM_RC, f, n); }

static void test_sbus_decode_vectors(void)
{
    uint8_t f[25];
    memset(f, 0, sizeof f);
    f[0] = 0x0F;
    f[1] = 0xFF;
    f[2] = 0x07 | 0x08; /* ch0 = 0x7FF, ch1 = 1 */
    uint16_t c[16];
    uint8_t flags;
    CHECK(rc_sbus_decode(f, c, &flags));
    CHECK_EQ(c[0], 0x7FF);
    CHECK_EQ(c[1], 1);
    CHECK_EQ(c[2], 0);
    f[22] = 0xE0; /* top 3 bits of the last byte: ch15's high bits */
    CHECK(rc_sbus_decode(f, c, &flags));
    CHECK_EQ(c[15], 0x700);
    f[24] = 0x55;
    CHECK(!rc_sbus_decode(f, c, &flags));
    f[24] = 0x14; /* S.BUS2 slot marker */
    CHECK(rc_sbus_decode(f, c, &flags));
    CHECK_EQ(rc_sbus_to_us(172), 988);
    CHECK_EQ(rc_sbus_to_us(992), 1500);
    CHECK_EQ(rc_sbus_to_us(1811), 2012);
}

static void test_sbus_stream(void)
{
    setup_sbus();
    CHECK_EQ(hp_stream_baud(HP_STREAM_RC), 100000);
    CHECK_EQ(hp_stream_parity(HP_STREAM_RC), HAL_PARITY_EVEN);
    CHECK_EQ(hp_stream_stop_bits(HP_STREAM_RC), 2);
    uint16_t ch[16];
    for (int i = 0; i < 16; i++) {
        ch[i] = (uint16_t)(172 + 100 * i);
    }
    uint8_t f[25];
    sbus_encode(ch, 0, 0x00, f);
    hp_time_advance(7000);
    send(f, 25);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_r.sample.count, 16);
    CHECK_EQ(g_r.sample.channels[0], 988);
    CHECK_EQ(g_r.sample.channels[8], rc_sbus_to_us(972));
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_OK);
    CHECK_EQ(g_r.sample.protocol, RC_PROTO_SBUS);
    CHECK_EQ(g_r.health, DRV_HEALTH_OK);
    /* leading garbage, then two frames in one burst */
    static const uint8_t junk[] = {0x12, 0x0F, 0x99};
    send(junk, sizeof junk);
    send(f, 25);
    ch[0] = 1811;
    sbus_encode(ch, 0, 0x00, f);
    send(f, 25);
    poll_all();
    CHECK_EQ(g_r.sample.channels[0], 2012);
    CHECK_EQ(g_r.cnt.frames, 3);
    CHECK(g_r.cnt.bad_frames >= 1); /* the 0x0F inside the junk was not a header */
}

static void test_sbus_lost_and_failsafe(void)
{
    setup_sbus();
    uint16_t ch[16];
    for (int i = 0; i < 16; i++) ch[i] = 992;
    ch[4] = 1811; /* takeover switch up */
    uint8_t f[25];
    sbus_encode(ch, 0, 0, f);
    send(f, 25);
    poll_all();
    CHECK(rc_takeover_active(&g_r, 4, 1700));
    CHECK(!rc_takeover_active(&g_r, 3, 1700));
    CHECK(!rc_takeover_active(&g_r, 0xFF, 1700));
    CHECK(!rc_takeover_active(&g_r, 16, 1700));
    /* a lost frame: the receiver repeats values; we keep the last good ones */
    uint16_t other[16];
    for (int i = 0; i < 16; i++) other[i] = 172;
    sbus_encode(other, RC_SBUS_FLAG_FRAME_LOST, 0, f);
    hp_time_advance(7000);
    send(f, 25);
    poll_all();
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_FRAME_LOST);
    CHECK_EQ(g_r.sample.channels[4], 2012);
    CHECK(rc_takeover_active(&g_r, 4, 1700)); /* still in contact */
    CHECK_EQ(g_r.cnt.lost_frames, 1);
    /* failsafe: the pilot's switch no longer counts */
    sbus_encode(ch, RC_SBUS_FLAG_FAILSAFE | RC_SBUS_FLAG_FRAME_LOST, 0, f);
    hp_time_advance(7000);
    send(f, 25);
    poll_all();
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_FAILSAFE);
    CHECK(!rc_takeover_active(&g_r, 4, 1700));
    CHECK_EQ(g_r.cnt.failsafe_frames, 1);
    /* silence: NONE after 100 ms */
    sbus_encode(ch, 0, 0, f);
    send(f, 25);
    poll_all();
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_OK);
    hp_time_advance(101000);
    CHECK(rc_poll(&g_r, hal_time_us()));
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_NONE);
    CHECK(!rc_takeover_active(&g_r, 4, 1700));
    CHECK_EQ(g_r.cnt.timeouts, 1);
    CHECK_EQ(g_r.health, DRV_HEALTH_STALE);
}

static void test_sbus_truncated_and_bad_end(void)
{
    setup_sbus();
    uint16_t ch[16];
    for (int i = 0; i < 16; i++) ch[i] = 500;
    uint8_t f[25];
    sbus_encode(ch, 0, 0, f);
    /* a frame with a byte lost on the wire, then the line idles */
    send(f, 20);
    poll_all();
    hp_time_advance(2000);
    poll_all();
    CHECK_EQ(g_r.cnt.bad_frames, 1);
    hp_time_advance(5000);
    send(f, 25);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_r.sample.channels[0], rc_sbus_to_us(500));
    /* wrong end byte */
    f[24] = 0xAA;
    send(f, 25);
    CHECK_EQ(poll_all(), 0);
    CHECK(g_r.cnt.bad_frames >= 2);
    CHECK_EQ(g_r.cnt.frames, 1);
    CHECK(rc_errors(&g_r) >= 2);
}

/* One PPM frame after its first rising edge (already queued): one
 * interval per channel, then the sync gap, ending with the next frame's
 * first rising edge. */
static void ppm_frame(uint32_t *t, const uint16_t *w, unsigned n)
{
    for (unsigned i = 0; i < n; i++) {
        *t += w[i];
        hp_edge_push(HAL_EDGES_PPM, *t, true);
    }
    *t += 8000;
    hp_edge_push(HAL_EDGES_PPM, *t, true);
}

static void test_ppm(void)
{
    hp_power_on();
    rc_cfg c = {RC_PROTO_PPM, NULL, HAL_EDGES_PPM, 0};
    rc_init(&g_r, &c, 0);
    uint16_t w[8] = {1500, 1100, 1900, 1000, 2000, 1200, 1300, 1400};
    uint32_t t = 1000;
    hp_edge_push(HAL_EDGES_PPM, t, true);
    /* the first frame only synchronises (we join mid-stream) */
    ppm_frame(&t, w, 8);
    CHECK(!rc_poll(&g_r, t));
    ppm_frame(&t, w, 8);
    hp_time_set(t);
    CHECK(rc_poll(&g_r, t));
    CHECK_EQ(g_r.sample.count, 8);
    for (int i = 0; i < 8; i++) {
        CHECK_EQ(g_r.sample.channels[i], w[i]);
    }
    CHECK_EQ(g_r.sample.protocol, RC_PROTO_PPM);
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_OK);
    uint32_t frames = g_r.cnt.frames;
    /* a glitch (a 300 us spike) voids that frame */
    uint16_t g[9] = {1500, 300, 800, 1900, 1000, 2000, 1200, 1300, 1400};
    ppm_frame(&t, g, 9);
    hp_time_set(t);
    rc_poll(&g_r, t);
    CHECK_EQ(g_r.cnt.frames, frames);
    CHECK_EQ(g_r.cnt.glitches, 1);
    CHECK_EQ(g_r.cnt.bad_frames, 1);
    /* too few channels */
    uint16_t w3[3] = {1500, 1500, 1500};
    ppm_frame(&t, w3, 3);
    hp_time_set(t);
    rc_poll(&g_r, t);
    CHECK_EQ(g_r.cnt.frames, frames);
    CHECK_EQ(g_r.cnt.bad_frames, 2);
    /* and good frames again */
    ppm_frame(&t, w, 8);
    hp_time_set(t);
    CHECK(rc_poll(&g_r, t));
    CHECK_EQ(g_r.cnt.frames, frames + 1);
    /* switching protocol re-initialises and keeps the counters */
    rc_set_protocol(&g_r, RC_PROTO_SBUS, t);
    CHECK_EQ(g_r.sample.signal, RC_SIGNAL_NONE);
    CHECK_EQ(g_r.cnt.frames, frames + 1);
}

static void test_bounded(void)
{
    setup_sbus();
    uint8_t flood[HP_RX_RING_RC];
    memset(flood, 0x0F, sizeof flood); /* nothing but would-be headers */
    send(flood, sizeof flood);
    uint64_t before = hp_stream_rx_taken(HP_STREAM_RC);
    rc_poll(&g_r, hal_time_us());
    CHECK(hp_stream_rx_taken(HP_STREAM_RC) - before <= CFG_DRV_MAX_BYTES_PER_POLL);
    CHECK_EQ(g_r.cnt.frames, 0);
}

int main(void)
{
    RUN(test_sbus_decode_vectors);
    RUN(test_sbus_stream);
    RUN(test_sbus_lost_and_failsafe);
    RUN(test_sbus_truncated_and_bad_end);
    RUN(test_ppm);
    RUN(test_bounded);
    return test_summary("test_drv_rc");
}
