/* u-blox driver: configuration bytes, UBX NAV-PVT, NMEA fallback, and every
 * malformed input, through the host port's GPS stream. */
#include <string.h>

#include "gps_ublox.h"
#include "host_port.h"
#include "test_drv_util.h"

static gps_dev g_d;

static void start(gps_generation gen)
{
    hp_power_on();
    gps_cfg c = {hp_stream(HP_STREAM_GPS), gen, 0, 0, 0, 0};
    gps_init(&g_d, &c, hal_time_us());
}

static void feed(const void *b, size_t n)
{
    hp_stream_inject(HP_STREAM_GPS, b, n);
}

static int poll_all(void)
{
    int samples = 0;
    for (int i = 0; i < 50 && hp_stream_rx_pending(HP_STREAM_GPS) > 0; i++) {
        samples += gps_poll(&g_d, hal_time_us()) ? 1 : 0;
    }
    samples += gps_poll(&g_d, hal_time_us()) ? 1 : 0;
    return samples;
}

static size_t drain(uint8_t *b, size_t cap) { return hp_stream_drain(HP_STREAM_GPS, b, cap); }

static void test_checksum_vectors(void)
{
    /* UBX-ACK-ACK for CFG-MSG and CFG-RATE 10 Hz: frames published with
     * the u-blox protocol documentation and every driver that uses it. */
    static const uint8_t ack[] = {0xB5, 0x62, 0x05, 0x01, 0x02, 0x00, 0x06, 0x01, 0x0F, 0x38};
    uint8_t a, b;
    gps_ubx_checksum(ack + 2, 6, &a, &b);
    CHECK_EQ(a, 0x0F);
    CHECK_EQ(b, 0x38);
    static const uint8_t rate[] = {0xB5, 0x62, 0x06, 0x08, 0x06, 0x00, 0x64, 0x00,
                                   0x01, 0x00, 0x01, 0x00, 0x7A, 0x12};
    uint8_t f[32];
    uint8_t p[6] = {0x64, 0, 1, 0, 1, 0};
    CHECK_EQ(gps_ubx_frame(6, 8, p, 6, f, sizeof f), sizeof rate);
    CHECK(memcmp(f, rate, sizeof rate) == 0);
    CHECK_EQ(gps_ubx_frame(6, 8, p, 6, f, 13), 0); /* does not fit */
}

static void test_config_m10(void)
{
    start(GPS_GEN_M9_M10);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 38400); /* M9/M10 power-on baud */
    static const uint8_t valset[] = {
        0xB5, 0x62, 0x06, 0x8A, 0x31, 0x00, 0x00, 0x03, 0x00, 0x00, 0x01, 0x00, 0x52, 0x40, 0x00,
        0xC2, 0x01, 0x00, 0x01, 0x00, 0x73, 0x10, 0x01, 0x02, 0x00, 0x73, 0x10, 0x01, 0x01, 0x00,
        0x74, 0x10, 0x01, 0x02, 0x00, 0x74, 0x10, 0x00, 0x01, 0x00, 0x21, 0x30, 0x64, 0x00, 0x02,
        0x00, 0x21, 0x30, 0x01, 0x00, 0x07, 0x00, 0x91, 0x20, 0x01, 0xF4, 0x4B};
    uint8_t tx[256];
    CHECK_EQ(drain(tx, sizeof tx), sizeof valset);
    CHECK(memcmp(tx, valset, sizeof valset) == 0);
    /* the ring is empty now; 10 ms later the driver moves to 115200 */
    hp_time_advance(1000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 38400);
    hp_time_advance(10000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 115200);
    CHECK_EQ(drain(tx, sizeof tx), sizeof valset); /* repeated at the new baud */
    CHECK_EQ(g_d.cstate, GPS_CFG_ST_RUN);
    /* the receiver acknowledges */
    static const uint8_t ackv[] = {0xB5, 0x62, 0x05, 0x01, 0x02, 0x00, 0x06, 0x8A, 0x98, 0xC1};
    feed(ackv, sizeof ackv);
    poll_all();
    CHECK_EQ(g_d.cnt.acks, 1);
    CHECK_EQ(g_d.cnt.ubx_ok, 1);
    static const uint8_t nak[] = {0xB5, 0x62, 0x05, 0x00, 0x02, 0x00, 0x06, 0x8A, 0x97, 0xBC};
    feed(nak, sizeof nak);
    poll_all();
    CHECK_EQ(g_d.cnt.naks, 1);
}

/* With the UART sending at 9600 baud for real, the driver must not switch
 * the baud before its CFG-PRT (28 bytes, 29.2 ms) has left. */
static void test_config_waits_for_the_line(void)
{
    hp_power_on();
    hp_stream_pace(HP_STREAM_GPS, true);
    gps_cfg c = {hp_stream(HP_STREAM_GPS), GPS_GEN_M8, 0, 0, 0, 0};
    gps_init(&g_d, &c, hal_time_us());
    uint8_t line[64];
    size_t got = 0;
    uint64_t t_switch = 0;
    for (int i = 0; i < 100 && t_switch == 0; i++) {
        (void)gps_poll(&g_d, hal_time_us());
        if (hp_stream_baud(HP_STREAM_GPS) == 115200) {
            t_switch = hp_time_now();
        }
        got += hp_stream_drain(HP_STREAM_GPS, line + got, sizeof line - got);
        hp_time_advance(1000);
    }
    CHECK_EQ(got, 28); /* the whole CFG-PRT made it out at 9600 */
    CHECK(t_switch >= 29167 + 10000);
    CHECK(t_switch <= 29167 + 12000);
}

static void test_config_m8_and_retry(void)
{
    start(GPS_GEN_M8);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 9600);
    static const uint8_t prt[] = {0xB5, 0x62, 0x06, 0x00, 0x14, 0x00, 0x01, 0x00, 0x00, 0x00,
                                  0xC0, 0x08, 0x00, 0x00, 0x00, 0xC2, 0x01, 0x00, 0x03, 0x00,
                                  0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0xAA, 0x52};
    static const uint8_t rate[] = {0xB5, 0x62, 0x06, 0x08, 0x06, 0x00, 0x64, 0x00,
                                   0x01, 0x00, 0x01, 0x00, 0x7A, 0x12};
    static const uint8_t msg[] = {0xB5, 0x62, 0x06, 0x01, 0x03, 0x00, 0x01, 0x07, 0x01, 0x13, 0x51};
    uint8_t tx[256];
    CHECK_EQ(drain(tx, sizeof tx), sizeof prt);
    CHECK(memcmp(tx, prt, sizeof prt) == 0);
    (void)gps_poll(&g_d, hal_time_us()); /* sees the ring empty */
    hp_time_advance(9000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 9600); /* 10 ms not over yet */
    hp_time_advance(1000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 115200);
    size_t n = drain(tx, sizeof tx);
    CHECK_EQ(n, sizeof rate + sizeof msg);
    CHECK(memcmp(tx, rate, sizeof rate) == 0);
    CHECK(memcmp(tx + sizeof rate, msg, sizeof msg) == 0);
    CHECK_EQ(g_d.cnt.configs_sent, 1);

    /* silence: after 2 s a new round starts, this time from the working baud */
    for (int i = 0; i < 25; i++) {
        hp_time_advance(100000);
        (void)gps_poll(&g_d, hal_time_us());
    }
    CHECK_EQ(g_d.cnt.configs_sent, 2);
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 115200);
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT); /* nothing valid ever arrived */
    /* TX ring never drained (nobody listening): the wait gives up after 200 ms */
    for (int i = 0; i < 3; i++) {
        hp_time_advance(100000);
        (void)gps_poll(&g_d, hal_time_us());
    }
    CHECK_EQ(g_d.cstate, GPS_CFG_ST_RUN);
    drain(tx, sizeof tx);
    /* still silent: the third round only listens, at the power-on baud */
    for (int i = 0; i < 20; i++) {
        hp_time_advance(100000);
        (void)gps_poll(&g_d, hal_time_us());
    }
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 9600);
    CHECK_EQ(g_d.cnt.configs_sent, 2);
    CHECK_EQ(drain(tx, sizeof tx), 0);
    /* an NMEA-only receiver at 9600 is heard, and the round is kept */
    static const char gga[] = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n";
    for (int i = 0; i < 30; i++) {
        hp_stream_inject(HP_STREAM_GPS, (const uint8_t *)gga, sizeof gga - 1);
        hp_time_advance(100000);
        (void)gps_poll(&g_d, hal_time_us());
    }
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 9600);
    CHECK_EQ(g_d.cnt.configs_sent, 2);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    CHECK_EQ(g_d.sample.source, GPS_SRC_NMEA);
}

/* A NAV-PVT payload with chosen values (offsets: UBX-NAV-PVT). */
static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static size_t nav_pvt(uint8_t *out, uint32_t itow, int32_t lat, int32_t lon)
{
    uint8_t p[92];
    memset(p, 0, sizeof p);
    put32(p + 0, itow);
    p[4] = 0xEA; p[5] = 0x07; /* 2026 */
    p[6] = 12; p[7] = 12; p[8] = 1; p[9] = 2; p[10] = 3;
    p[11] = 0x07;  /* validDate | validTime | fullyResolved */
    p[20] = 3;     /* 3D fix */
    p[21] = 0x01;  /* gnssFixOK */
    p[23] = 17;    /* numSV */
    put32(p + 24, (uint32_t)lon);
    put32(p + 28, (uint32_t)lat);
    put32(p + 32, 45000);             /* height 45 m */
    put32(p + 36, 12000);             /* hMSL 12 m */
    put32(p + 40, 1500);              /* hAcc 1.5 m */
    put32(p + 44, 2500);
    put32(p + 48, (uint32_t)-1200);   /* velN -1.2 m/s */
    put32(p + 52, 300);
    put32(p + 56, 50);
    put32(p + 68, 400);               /* sAcc */
    p[76] = 0x8F; p[77] = 0x00;       /* pDOP 1.43 */
    return gps_ubx_frame(1, 7, p, 92, out, 128);
}

static void test_nav_pvt(void)
{
    start(GPS_GEN_NONE);
    CHECK_EQ(hp_stream_baud(HP_STREAM_GPS), 115200);
    uint8_t f[128];
    size_t n = nav_pvt(f, 345600000u, 312169775, 1215470000);
    CHECK_EQ(n, 100);
    feed(f, n);
    hp_time_advance(777);
    CHECK_EQ(poll_all(), 1);
    const gps_sample *s = &g_d.sample;
    CHECK_EQ(s->t_us, 777);
    CHECK_EQ(s->itow_ms, 345600000u);
    CHECK_EQ(s->year, 2026);
    CHECK_EQ(s->month, 12);
    CHECK_EQ(s->second, 3);
    CHECK_EQ(s->valid, 7);
    CHECK_EQ(s->fix_type, 3);
    CHECK_EQ(s->flags, 1);
    CHECK_EQ(s->num_sv, 17);
    CHECK_EQ(s->lat, 312169775);
    CHECK_EQ(s->lon, 1215470000);
    CHECK_EQ(s->height, 45000);
    CHECK_EQ(s->hmsl, 12000);
    CHECK_EQ(s->h_acc, 1500);
    CHECK_EQ(s->v_acc, 2500);
    CHECK_EQ(s->vel_n, -1200);
    CHECK_EQ(s->vel_e, 300);
    CHECK_EQ(s->vel_d, 50);
    CHECK_EQ(s->s_acc, 400);
    CHECK_EQ(s->pdop, 143);
    CHECK_EQ(s->source, GPS_SRC_UBX);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);

    /* one byte per poll: the parser keeps its place across polls */
    n = nav_pvt(f, 345600100u, -335000000, -700000000);
    int got = 0;
    for (size_t i = 0; i < n; i++) {
        feed(f + i, 1);
        got += gps_poll(&g_d, hal_time_us()) ? 1 : 0;
    }
    CHECK_EQ(got, 1);
    CHECK_EQ(g_d.sample.lat, -335000000);
    CHECK_EQ(g_d.sample.lon, -700000000);
    CHECK_EQ(g_d.cnt.nav_pvt, 2);
}

static void test_bad_ubx(void)
{
    start(GPS_GEN_NONE);
    uint8_t f[128], g[128];
    size_t n = nav_pvt(f, 1000, 1, 2);
    f[50] ^= 0x01; /* one flipped bit in the payload */
    feed(f, n);
    CHECK_EQ(poll_all(), 0);
    CHECK_EQ(g_d.cnt.ubx_bad_checksum, 1);
    n = nav_pvt(f, 1100, 3, 4);
    f[n - 1] ^= 0xFF; /* bad CK_B */
    feed(f, n);
    n = nav_pvt(g, 1200, 5, 6);
    feed(g, n);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.cnt.ubx_bad_checksum, 2);
    CHECK_EQ(g_d.sample.itow_ms, 1200);

    /* truncated NAV-PVT (receiver reset mid-frame) followed by a whole one:
     * the truncated frame swallows the next one's start, fails its
     * checksum, and the rescan finds the whole frame inside it */
    n = nav_pvt(f, 1300, 7, 8);
    feed(f, 40);
    n = nav_pvt(g, 1400, 9, 10);
    feed(g, n);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.cnt.ubx_bad_checksum, 3);
    CHECK_EQ(g_d.sample.itow_ms, 1400);
    CHECK_EQ(g_d.sample.lat, 9);

    /* NAV-PVT with the wrong length (84: the u-blox 7 layout) */
    uint8_t p[84];
    memset(p, 0, sizeof p);
    n = gps_ubx_frame(1, 7, p, sizeof p, f, sizeof f);
    feed(f, n);
    n = nav_pvt(g, 1500, 11, 12);
    feed(g, n);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.cnt.ubx_bad_length, 1);
    CHECK_EQ(g_d.sample.itow_ms, 1500);

    /* garbage between frames, and an unknown long message, are harmless */
    static const uint8_t junk[] = {0x00, 0xB5, 0x00, 0x62, 0xFF, 0xB5, 0xB5, 0x13};
    feed(junk, sizeof junk);
    uint8_t big[300];
    memset(big, 0x55, sizeof big);
    uint8_t bf[320];
    n = gps_ubx_frame(0x0A, 0x04, big, 200, bf, sizeof bf); /* MON-VER sized */
    feed(bf, n);
    n = nav_pvt(g, 1600, 13, 14);
    feed(g, n);
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.cnt.ubx_long, 1);
    CHECK_EQ(g_d.sample.itow_ms, 1600);
    CHECK_EQ(g_d.cnt.ubx_bad_checksum, 3);
    CHECK_EQ(gps_errors(&g_d), 4);
}

static void feed_str(const char *s) { feed(s, strlen(s)); }

static void test_nmea(void)
{
    start(GPS_GEN_NONE);
    feed_str("$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n");
    CHECK_EQ(poll_all(), 0); /* RMC alone carries no altitude: waits for GGA */
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n");
    CHECK_EQ(poll_all(), 1);
    const gps_sample *s = &g_d.sample;
    CHECK_EQ(s->source, GPS_SRC_NMEA);
    CHECK_EQ(s->lat, 481173000);  /* 48 deg 07.038 min */
    CHECK_EQ(s->lon, 115166667);  /* 11 deg 31.000 min */
    CHECK_EQ(s->hmsl, 545400);
    CHECK_EQ(s->height, 592300);  /* + geoid separation 46.9 m */
    CHECK_EQ(s->num_sv, 8);
    CHECK_EQ(s->fix_type, 3);
    CHECK_EQ(s->flags, 1);
    CHECK_EQ(s->pdop, 90);        /* HDOP 0.9 */
    CHECK_EQ(s->hour, 12);
    CHECK_EQ(s->minute, 35);
    CHECK_EQ(s->second, 19);
    CHECK_EQ(s->year, 1994);
    CHECK_EQ(s->month, 3);
    CHECK_EQ(s->day, 23);
    CHECK_EQ(s->valid, 3);
    /* 22.4 kn at 84.4 deg: 11.52 m/s, mostly east */
    CHECK_NEAR(s->vel_e, 11523.5 * 0.99523, 3);
    CHECK_NEAR(s->vel_n, 11523.5 * 0.09758, 3);
    CHECK_EQ(s->h_acc, UINT32_MAX);
    CHECK_EQ(g_d.cnt.nmea_ok, 2);

    feed_str("$GNGGA,000001.00,3112.01865,N,12132.82000,E,2,12,0.80,10.5,M,9.2,M,,*46\r\n");
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.sample.lat, 312003108); /* 31 deg 12.01865 min */
    CHECK_EQ(g_d.sample.lon, 1215470000);

    /* a wrong checksum, a corrupted character, a sentence without '*' */
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*48\r\n");
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*4\r\n");
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,\r\n");
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n");
    static const char cut[] = "$GPGGA,123519,4807.038,N,0113";
    feed(cut, sizeof cut - 1);
    feed_str("$GPGSV,1,1,01,01,40,083,46*44\r\n");
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.cnt.nmea_bad_checksum, 1);
    CHECK_EQ(g_d.cnt.nmea_malformed, 3); /* '*4', no '*', cut by '$' */
    CHECK(g_d.cnt.nmea_other >= 1);

    /* a field that fails to parse under a good checksum: minutes >= 60 */
    feed_str("$GPGGA,123519,4867.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*41\r\n");
    CHECK_EQ(poll_all(), 0);
    CHECK_EQ(g_d.cnt.nmea_malformed, 4);

    /* southern and western hemispheres, 6 minute decimals, dead reckoning,
     * negative altitude and geoid separation */
    feed_str("$GPGGA,235959.50,3356.123456,S,07033.000000,W,6,04,2.5,-12.3,M,-3.0,M,,*63\r\n");
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.sample.lat, -339353909);
    CHECK_EQ(g_d.sample.lon, -705500000);
    CHECK_EQ(g_d.sample.fix_type, 1);
    CHECK_EQ(g_d.sample.flags, 0); /* dead reckoning is not gnssFixOK */
    CHECK_EQ(g_d.sample.itow_ms, 86399500);
    CHECK_EQ(g_d.sample.hmsl, -12300);
    CHECK_EQ(g_d.sample.height, -15300);
    CHECK_EQ(g_d.sample.num_sv, 4);
    CHECK_EQ(g_d.sample.pdop, 250);
    /* no fix: reported as such */
    feed_str("$GNGGA,000000.00,,,,,0,00,99.99,,,,,,*78\r\n");
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.sample.fix_type, 0);
    CHECK_EQ(g_d.sample.flags, 0);
    CHECK_EQ(g_d.sample.num_sv, 0);
    /* RMC with status V: the date counts, no velocity */
    feed_str("$GNRMC,000000.00,V,,,,,,,010125,,,N*64\r\n");
    CHECK_EQ(poll_all(), 0);
    CHECK_EQ(g_d.nmea_acc.year, 2025);
    CHECK_EQ(g_d.nmea_acc.day, 1);
    /* lower-case checksum digits are valid; an unknown sentence is counted apart */
    uint32_t other = g_d.cnt.nmea_other;
    feed_str("$GPXYZ,1,2*4f\r\n");
    poll_all();
    CHECK_EQ(g_d.cnt.nmea_other, other + 1);
    /* more fields than any GGA has */
    uint32_t bad = g_d.cnt.nmea_malformed;
    feed_str("$GNGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,,extra,fields,x,y,z,w*30\r\n");
    CHECK_EQ(poll_all(), 0);
    CHECK_EQ(g_d.cnt.nmea_malformed, bad + 1);

    /* a sentence longer than NMEA's 82 characters */
    char longs[120];
    memset(longs, 'A', sizeof longs);
    longs[0] = '$';
    feed(longs, sizeof longs);
    feed_str("\r\n");
    poll_all();
    CHECK_EQ(g_d.cnt.nmea_malformed, bad + 2);
}

static void test_ubx_preferred_over_nmea(void)
{
    start(GPS_GEN_NONE);
    uint8_t f[128];
    size_t n = nav_pvt(f, 5000, 100, 200);
    feed(f, n);
    CHECK_EQ(poll_all(), 1);
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n");
    CHECK_EQ(poll_all(), 0);
    CHECK_EQ(g_d.sample.source, GPS_SRC_UBX);
    CHECK_EQ(g_d.cnt.nmea_ok, 1);
    /* 2 s without NAV-PVT: NMEA takes over */
    hp_time_advance(2100000);
    feed_str("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n");
    CHECK_EQ(poll_all(), 1);
    CHECK_EQ(g_d.sample.source, GPS_SRC_NMEA);
}

/* ---- resync after failed frames (issue 14 item 1) --------------------------------- */

/* Polls until the ring and the driver's own backlog are empty, recording the
 * iTOW of every sample gps_poll reports (in order). */
static int poll_collect(uint32_t *itows, int cap)
{
    int k = 0;
    for (int i = 0; i < 200; i++) {
        bool more = hp_stream_rx_pending(HP_STREAM_GPS) > 0 || gps_backlog(&g_d) > 0;
        if (gps_poll(&g_d, hal_time_us())) {
            if (k < cap) {
                itows[k] = g_d.sample.itow_ms;
            }
            k++;
        } else if (!more) {
            break;
        }
    }
    return k;
}

/* Test frames whose payload and checksum hold neither a sync byte (0xB5)
 * nor '$': what the rescan finds in them is then only what the test put
 * there, and the counters can be checked exactly. */
static size_t clean_pvt(uint8_t *out, uint32_t itow)
{
    for (uint32_t k = 0; k < 256; k++) {
        size_t n = nav_pvt(out, itow, (int32_t)(100 + k), 200);
        bool clean = true;
        for (size_t i = 2; i < n; i++) {
            if (out[i] == 0xB5 || out[i] == '$') {
                clean = false;
            }
        }
        if (clean) {
            return n;
        }
    }
    return 0;
}

/* The example: three bytes of a NAV-PVT (B5 62 01), then whole
 * frames. The cut header reads as class 01, id B5, length 354. */
static void test_truncated_header_example(void)
{
    start(GPS_GEN_NONE);
    uint8_t f[128];
    static const uint8_t cut[] = {0xB5, 0x62, 0x01};
    feed(cut, sizeof cut);
    for (uint32_t k = 0; k < 3; k++) {
        size_t n = clean_pvt(f, 2000 + 100 * k);
        feed(f, n);
    }
    uint32_t it[8];
    CHECK_EQ(poll_collect(it, 8), 3);
    CHECK_EQ(it[0], 2000);
    CHECK_EQ(it[1], 2100);
    CHECK_EQ(it[2], 2200);
    CHECK_EQ(g_d.cnt.nav_pvt, 3);
}

/* A NAV-PVT cut after every length from 1 to 99 bytes (inside its header,
 * its payload, its checksum), followed by three whole ones: the three are
 * decoded, in order, and the cut one costs only itself. Run with the bytes
 * arriving at once and one byte per poll. */
static void test_truncated_every_offset(void)
{
    uint8_t cutf[128], f[128];
    size_t full = clean_pvt(cutf, 999000);
    CHECK_EQ(full, 100);
    for (int bytewise = 0; bytewise < 2; bytewise++) {
        for (size_t cut = 1; cut < full; cut++) {
            start(GPS_GEN_NONE);
            feed(cutf, cut);
            if (bytewise) {
                (void)gps_poll(&g_d, hal_time_us());
            }
            uint32_t it[8];
            int got = 0;
            for (uint32_t k = 0; k < 3; k++) {
                size_t n = clean_pvt(f, 3000 + 100 * k);
                if (bytewise) {
                    for (size_t i = 0; i < n; i++) {
                        feed(f + i, 1);
                        if (gps_poll(&g_d, hal_time_us()) && got < 8) {
                            it[got++] = g_d.sample.itow_ms;
                        }
                    }
                } else {
                    feed(f, n);
                }
            }
            got += poll_collect(it + got, 8 - got);
            int before = g_failures;
            CHECK_EQ(got, 3);
            CHECK_EQ(it[0], 3000);
            CHECK_EQ(it[1], 3100);
            CHECK_EQ(it[2], 3200);
            /* the cut frame is seen as one failure: a bad checksum, a bad
             * length, or a header announcing more than a frame can hold */
            CHECK_EQ(g_d.cnt.ubx_bad_checksum + g_d.cnt.ubx_bad_length + g_d.cnt.ubx_long,
                     cut == 1 ? 0 : 1); /* a lone B5 before a frame is not one */
            CHECK_EQ(g_d.cnt.nmea_malformed + g_d.cnt.nmea_bad_checksum, 0);
            if (g_failures != before) {
                fprintf(stderr, "  (cut after %zu bytes, bytewise %d)\n", cut, bytewise);
            }
        }
    }
}

/* NMEA mixed in: a NAV-PVT cut at every offset followed by a GGA sentence
 * and a whole NAV-PVT (the sentence is decoded, the frame too), and a GGA
 * cut at every offset followed by a whole NAV-PVT. */
static void test_truncated_with_nmea(void)
{
    static const char gga[] = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n";
    uint8_t cutf[128], f[128];
    size_t full = clean_pvt(cutf, 888000);
    for (size_t cut = 1; cut < full; cut++) {
        start(GPS_GEN_NONE);
        feed(cutf, cut);
        feed(gga, sizeof gga - 1);
        size_t n = clean_pvt(f, 4000);
        feed(f, n);
        uint32_t it[8];
        int before = g_failures;
        int got = poll_collect(it, 8);
        /* GGA gives a sample only while no NAV-PVT came: here it is first */
        CHECK_EQ(got, 2);
        CHECK_EQ(g_d.cnt.nmea_ok, 1);
        CHECK_EQ(g_d.cnt.nav_pvt, 1);
        CHECK_EQ(g_d.sample.itow_ms, 4000);
        if (g_failures != before) {
            fprintf(stderr, "  (UBX cut after %zu bytes, then GGA)\n", cut);
        }
    }
    size_t glen = sizeof gga - 1;
    for (size_t cut = 1; cut + 1 < glen; cut++) { /* glen - 1 ends in CR: whole */
        start(GPS_GEN_NONE);
        feed(gga, cut);
        size_t n = clean_pvt(f, 5000);
        feed(f, n);
        feed(gga, glen);
        uint32_t it[8];
        int before = g_failures;
        int got = poll_collect(it, 8);
        CHECK(got >= 1);
        CHECK_EQ(g_d.cnt.nav_pvt, 1);
        CHECK_EQ(g_d.cnt.nmea_ok, 1); /* the whole one after the frame */
        CHECK_EQ(g_d.sample.itow_ms, 5000);
        if (g_failures != before) {
            fprintf(stderr, "  (GGA cut after %zu bytes, then UBX)\n", cut);
        }
    }
}

/* A long frame the driver cannot store (a NAV-SAT of 300 bytes) whose
 * payload holds a '$', a sync pair and a NAV-PVT header: it is rescanned,
 * what fails inside it is noise, not errors, and the next frame decodes. */
static void test_long_frame_payload_is_quiet(void)
{
    start(GPS_GEN_NONE);
    uint8_t p[300];
    memset(p, 0x11, sizeof p);
    static const uint8_t inner[] = {'$', 'G', 'P', 0x01, 0xB5, 0x62, 0x01, 0x07, 0x5C, 0x00};
    memcpy(p + 40, inner, sizeof inner);
    memcpy(p + 200, inner, sizeof inner);
    uint8_t lf[320], f[128];
    size_t n = gps_ubx_frame(0x01, 0x35, p, sizeof p, lf, sizeof lf);
    feed(lf, n);
    n = clean_pvt(f, 9000);
    feed(f, n);
    uint32_t it[4];
    CHECK_EQ(poll_collect(it, 4), 1);
    CHECK_EQ(it[0], 9000);
    CHECK_EQ(g_d.cnt.ubx_long, 1);
    CHECK(g_d.cnt.ubx_long_noise >= 2);
    CHECK_EQ(gps_errors(&g_d), 0);
}

/* Several NAV-PVT waiting in the ring (a stalled loop): every one reaches
 * the caller, one per poll, in order. */
static void test_backlog_every_solution(void)
{
    start(GPS_GEN_NONE);
    uint8_t f[128];
    for (uint32_t k = 0; k < 5; k++) {
        size_t n = clean_pvt(f, 6000 + 100 * k);
        feed(f, n);
    }
    uint32_t it[8];
    CHECK_EQ(poll_collect(it, 8), 5);
    for (uint32_t k = 0; k < 5; k++) {
        CHECK_EQ(it[k], 6000 + 100 * k);
    }
    CHECK_EQ(g_d.cnt.nav_pvt, 5);
    /* the same after a failed frame, whose rescan holds a whole frame */
    start(GPS_GEN_NONE);
    static const uint8_t cut[] = {0xB5, 0x62, 0x01, 0x07, 0x5C, 0x00, 0x11};
    feed(cut, sizeof cut);
    for (uint32_t k = 0; k < 4; k++) {
        size_t n = clean_pvt(f, 7000 + 100 * k);
        feed(f, n);
    }
    CHECK_EQ(poll_collect(it, 8), 4);
    for (uint32_t k = 0; k < 4; k++) {
        CHECK_EQ(it[k], 7000 + 100 * k);
    }
    CHECK_EQ(g_d.cnt.ubx_bad_checksum, 1);
}

/* ---- property: the driver finds exactly the frames a reference finds ---------------- */

static uint32_t g_rng = 1;
static uint32_t rnd(void)
{
    g_rng ^= g_rng << 13;
    g_rng ^= g_rng >> 17;
    g_rng ^= g_rng << 5;
    return g_rng;
}

/* An independent statement of the resync rule: scanning left to right, a
 * whole valid frame (sync pair, length within the buffer and right for
 * its class and id, good checksum) is consumed; anything else moves the
 * scan on by one byte. The NAV-PVT iTOWs found, in order. */
static int ref_decode(const uint8_t *b, size_t n, uint32_t *itows, int cap)
{
    int k = 0;
    size_t i = 0;
    while (i + 8 <= n) {
        if (b[i] == 0xB5 && b[i + 1] == 0x62) {
            uint8_t cls = b[i + 2], id = b[i + 3];
            size_t len = (size_t)b[i + 4] | ((size_t)b[i + 5] << 8);
            bool pvt = cls == 1 && id == 7, ack = cls == 5 && (id == 0 || id == 1);
            bool len_ok = len <= CFG_GPS_UBX_MAX_PAYLOAD && (!pvt || len == 92) && (!ack || len == 2);
            if (len_ok && i + 8 + len <= n) {
                uint8_t a = 0, c = 0;
                for (size_t j = i + 2; j < i + 6 + len; j++) {
                    a = (uint8_t)(a + b[j]);
                    c = (uint8_t)(c + a);
                }
                if (a == b[i + 6 + len] && c == b[i + 7 + len]) {
                    if (pvt && k < cap) {
                        const uint8_t *q = b + i + 6;
                        itows[k++] = (uint32_t)q[0] | ((uint32_t)q[1] << 8) | ((uint32_t)q[2] << 16) |
                                     ((uint32_t)q[3] << 24);
                    }
                    i += 8 + len;
                    continue;
                }
            }
        }
        i++;
    }
    return k;
}

static const uint8_t biased[] = {0xB5, 0x62, 0x01, 0x07, 0x5C, 0x00, '$', '\r', '\n', 0x05, 0x02};

/* Random streams of whole and cut NAV-PVT (payloads of random bytes, sync
 * pairs and '$' included), whole and cut GGA sentences, long frames, ACKs
 * and noise biased towards sync and header bytes, fed in random chunks: the
 * driver reports exactly the NAV-PVT the reference finds, in order. */
static void test_resync_matches_reference(void)
{
    static uint8_t st[6000];
    static const char gga[] = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n";
    int mismatches = 0, total = 0;
    for (uint32_t seed = 1; seed <= 400; seed++) {
        g_rng = seed * 2654435761u;
        size_t n = 0;
        uint32_t itow = 100;
        while (n < sizeof st - 600) {
            uint32_t kind = rnd() % 8;
            uint8_t f[512];
            size_t fl = 0;
            if (kind <= 2) { /* NAV-PVT, whole (2 of 3) or cut */
                uint8_t p[92];
                for (int i = 0; i < 92; i++)
                    p[i] = (rnd() % 4 == 0) ? biased[rnd() % sizeof biased] : (uint8_t)rnd();
                put32(p, itow += 100);
                fl = gps_ubx_frame(1, 7, p, 92, f, sizeof f);
                if (kind == 2)
                    fl = 1 + rnd() % (fl - 1);
            } else if (kind == 3) { /* GGA, whole or cut */
                fl = sizeof gga - 1;
                if (rnd() % 2)
                    fl = 1 + rnd() % (fl - 1);
                memcpy(f, gga, fl);
            } else if (kind == 4) { /* a long frame: cannot be stored */
                uint8_t p[400];
                uint16_t len = (uint16_t)(101 + rnd() % 300);
                for (int i = 0; i < len; i++)
                    p[i] = (rnd() % 4 == 0) ? biased[rnd() % sizeof biased] : (uint8_t)rnd();
                fl = gps_ubx_frame((uint8_t)rnd(), (uint8_t)rnd(), p, len, f, sizeof f);
            } else if (kind == 5) { /* an ACK, sometimes with a wrong length */
                uint8_t p[3] = {6, 0x8A, 0};
                fl = gps_ubx_frame(5, 1, p, (uint16_t)(rnd() % 8 == 0 ? 3 : 2), f, sizeof f);
            } else { /* noise */
                fl = rnd() % 24;
                for (size_t i = 0; i < fl; i++)
                    f[i] = (rnd() % 2) ? biased[rnd() % sizeof biased] : (uint8_t)rnd();
            }
            memcpy(st + n, f, fl);
            n += fl;
        }
        uint32_t want[64], got[64];
        int nw = ref_decode(st, n, want, 64);
        start(GPS_GEN_NONE);
        int ng = 0;
        size_t off = 0;
        while (off < n) {
            size_t c = 1 + rnd() % 300;
            if (c > n - off)
                c = n - off;
            CHECK_EQ(hp_stream_inject(HP_STREAM_GPS, st + off, c), c);
            off += c;
            for (int i = 0; i < 100; i++) {
                bool more = hp_stream_rx_pending(HP_STREAM_GPS) > 0 || gps_backlog(&g_d) > 0;
                if (gps_poll(&g_d, hal_time_us())) {
                    if (g_d.sample.source == GPS_SRC_UBX && ng < 64)
                        got[ng++] = g_d.sample.itow_ms;
                } else if (!more) {
                    break;
                }
            }
        }
        total += nw;
        bool same = ng == nw;
        for (int i = 0; same && i < nw; i++)
            same = got[i] == want[i];
        if (!same && mismatches++ < 3)
            fprintf(stderr, "  seed %u: reference %d NAV-PVT, driver %d\n", seed, nw, ng);
    }
    CHECK_EQ(mismatches, 0);
    CHECK(total > 400 * 5);
    printf("  resync property: 400 streams, %d NAV-PVT, %d mismatches\n", total, mismatches);
}

static void test_loss(void)
{
    start(GPS_GEN_NONE);
    hp_time_advance(1100000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);
    uint8_t f[128];
    size_t n = nav_pvt(f, 5000, 100, 200);
    feed(f, n);
    poll_all();
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    hp_time_advance(900000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    hp_time_advance(200000);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(g_d.health, DRV_HEALTH_STALE);
    CHECK_EQ(g_d.cnt.stale, 1);
}

static void test_not_wired(void)
{
    hp_power_on();
    gps_cfg c = {NULL, GPS_GEN_M8, 0, 0, 0, 0};
    gps_init(&g_d, &c, 0);
    CHECK(!gps_poll(&g_d, 1000));
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);
}

static void test_bounded_work(void)
{
    start(GPS_GEN_NONE);
    uint8_t junk[HP_RX_RING_GPS];
    for (size_t i = 0; i < sizeof junk; i++) {
        junk[i] = (uint8_t)(i * 37u + 0xB5u);
    }
    feed(junk, sizeof junk);
    uint64_t before = hp_stream_rx_taken(HP_STREAM_GPS);
    (void)gps_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_stream_rx_taken(HP_STREAM_GPS) - before, CFG_DRV_MAX_BYTES_PER_POLL);
    CHECK_EQ(hp_stream_rx_pending(HP_STREAM_GPS), sizeof junk - CFG_DRV_MAX_BYTES_PER_POLL);
    /* hostile input: sync pairs everywhere, lengths pointing nowhere */
    uint8_t evil[HP_RX_RING_GPS];
    for (size_t i = 0; i < sizeof evil; i += 2) {
        evil[i] = 0xB5;
        evil[i + 1] = 0x62;
    }
    for (int i = 0; i < 10; i++) {
        (void)gps_poll(&g_d, hal_time_us()); /* the rest of the junk */
    }
    CHECK_EQ(hp_stream_rx_pending(HP_STREAM_GPS), 0);
    feed(evil, sizeof evil);
    for (int i = 0; i < 10; i++) {
        (void)gps_poll(&g_d, hal_time_us());
    }
    CHECK_EQ(hp_stream_rx_pending(HP_STREAM_GPS), 0);
    uint8_t f[128];
    size_t n = nav_pvt(f, 7000, 1, 1);
    feed(f, n);
    CHECK_EQ(poll_all(), 1); /* still parses after the flood */
}

int main(void)
{
    RUN(test_checksum_vectors);
    RUN(test_config_m10);
    RUN(test_config_m8_and_retry);
    RUN(test_config_waits_for_the_line);
    RUN(test_nav_pvt);
    RUN(test_bad_ubx);
    RUN(test_truncated_header_example);
    RUN(test_truncated_every_offset);
    RUN(test_truncated_with_nmea);
    RUN(test_long_frame_payload_is_quiet);
    RUN(test_backlog_every_solution);
    RUN(test_resync_matches_reference);
    RUN(test_nmea);
    RUN(test_ubx_preferred_over_nmea);
    RUN(test_loss);
    RUN(test_bounded_work);
    RUN(test_not_wired);
    return test_summary("test_drv_gps");
}
