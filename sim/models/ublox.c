#include "ublox.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "simmath.h"

#define UBX_SYNC1 0xB5u
#define UBX_SYNC2 0x62u
#define UBX_NAV 0x01u
#define UBX_NAV_PVT 0x07u
#define UBX_NAV_PVT_LEN 92u
#define UBX_ACK 0x05u
#define UBX_CFG 0x06u
#define M10_POWER_ON_BAUD 38400u /* M10 SPG 5.10: CFG-UART1-BAUDRATE default */
#define KEY_UART1_BAUDRATE 0x40520001u
#define KEY_UART1OUTPROT_UBX 0x10740001u
#define KEY_UART1OUTPROT_NMEA 0x10740002u
#define KEY_MSGOUT_NAV_PVT_UART1 0x20910007u
#define KEY_RATE_MEAS 0x30210001u
/* Board time 0 is 2026-06-01 12:00:00 UTC: day 20605 since 1970-01-01 (a
 * Monday). GPS day 0 (Sunday 1980-01-06) is Unix day 3657, so the start is
 * GPS day 16948, weekday 1 (tests/sim/test_ublox_time.py checks iTOW
 * against the UTC fields with an independent datetime computation). */
#define START_UNIX_DAYS 20605
#define GPS_EPOCH_UNIX_DAYS 3657
#define GPS_START_SOD 43200u        /* 12:00:00 UTC */
#define GPS_LEAP_S 18u               /* GPS - UTC */

static void ubx_ck(const uint8_t *b, size_t n, uint8_t *a, uint8_t *c)
{
    uint8_t x = 0, y = 0;
    for (size_t i = 0; i < n; i++) {
        x = (uint8_t)(x + b[i]);
        y = (uint8_t)(y + x);
    }
    *a = x;
    *c = y;
}

static void send_ubx(ublox_model *m, uint64_t now_us, uint8_t cls, uint8_t id, const uint8_t *p, uint16_t len)
{
    uint8_t f[8 + 512];
    f[0] = UBX_SYNC1;
    f[1] = UBX_SYNC2;
    f[2] = cls;
    f[3] = id;
    f[4] = (uint8_t)(len & 0xFFu);
    f[5] = (uint8_t)(len >> 8);
    memcpy(f + 6, p, len);
    ubx_ck(f + 2, 4u + len, &f[6 + len], &f[7 + len]);
    if (m->bad_checksum) {
        f[7 + len] ^= 0x5Au;
    }
    uart_wire_send(&m->out, now_us, f, 8u + len);
}

void ublox_init(ublox_model *m, uint64_t seed, double sigma_h, double sigma_v, double sigma_vel)
{
    memset(m, 0, sizeof *m);
    sim_rng_seed(&m->rng, seed, 0x6B5u);
    m->sigma_h = sigma_h;
    m->sigma_v = sigma_v;
    m->sigma_vel = sigma_vel;
    m->tau_s = 30.0;
    m->geoid_sep_m = 9.5;
    m->power_on_baud = M10_POWER_ON_BAUD;
    m->err_n = sigma_h * sim_rng_normal(&m->rng);
    m->err_e = sigma_h * sim_rng_normal(&m->rng);
    m->err_d = sigma_v * sim_rng_normal(&m->rng);
    ublox_power_on(m, 0);
}

void ublox_power_on(ublox_model *m, uint64_t now_us)
{
    m->baud = m->power_on_baud;
    m->pending_baud = 0;
    uart_wire_init(&m->out, m->baud, 10);
    m->out_ubx = true;
    m->out_nmea = true;
    m->pvt_rate = 0;
    m->meas_ms = 1000;
    m->next_epoch_us = now_us + 500000u; /* first fix output 0.5 s after power-on (hot start) */
    m->rx_n = 0;
    m->rx_need = 0;
}

static uint32_t rd32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }

static void wr32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static void wr16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

/* Applies one CFG message; returns true to ACK, false to NAK. */
static bool apply_cfg(ublox_model *m, uint8_t id, const uint8_t *p, uint16_t len)
{
    switch (id) {
    case 0x00: /* CFG-PRT */
        if (len == 1) {
            return true; /* poll: accepted (the port config would follow) */
        }
        if (len != 20) {
            return false;
        }
        if (p[0] == 1) { /* UART1 */
            uint32_t baud = rd32(p + 8);
            uint16_t out = rd16(p + 14);
            m->out_ubx = (out & 1u) != 0;
            m->out_nmea = (out & 2u) != 0;
            if (baud >= 4800u && baud <= 921600u && baud != m->baud) {
                m->pending_baud = baud;
            }
        }
        return true;
    case 0x01: /* CFG-MSG */
        if (len == 3 || len == 8) {
            if (p[0] == UBX_NAV && p[1] == UBX_NAV_PVT) {
                m->pvt_rate = len == 3 ? p[2] : p[2 + 1]; /* rate on this port (UART1 = index 1) */
            }
            return true;
        }
        return len == 2; /* poll */
    case 0x08: /* CFG-RATE */
        if (len != 6) {
            return len == 0;
        }
        {
            uint16_t meas = rd16(p);
            if (meas < 25u) {
                return false;
            }
            m->meas_ms = meas;
        }
        return true;
    case 0x8A: /* CFG-VALSET: version, layers, reserved[2], then key/value pairs */
        if (len < 4) {
            return false;
        }
        for (uint16_t i = 4; i + 4u <= len;) {
            uint32_t key = rd32(p + i);
            uint8_t size_code = (uint8_t)((key >> 28) & 7u);
            uint16_t vs = size_code == 1 ? 1u : size_code == 2 ? 1u : size_code == 3 ? 2u : size_code == 4 ? 4u : size_code == 5 ? 8u : 0u;
            if (vs == 0 || i + 4u + vs > len) {
                return false;
            }
            const uint8_t *v = p + i + 4;
            switch (key) {
            case KEY_UART1_BAUDRATE: {
                uint32_t baud = rd32(v);
                if (baud < 4800u || baud > 921600u) {
                    return false;
                }
                if (baud != m->baud) {
                    m->pending_baud = baud;
                }
                break;
            }
            case KEY_UART1OUTPROT_UBX: m->out_ubx = v[0] != 0; break;
            case KEY_UART1OUTPROT_NMEA: m->out_nmea = v[0] != 0; break;
            case KEY_MSGOUT_NAV_PVT_UART1: m->pvt_rate = v[0]; break;
            case KEY_RATE_MEAS: {
                uint16_t meas = rd16(v);
                if (meas < 25u) {
                    return false;
                }
                m->meas_ms = meas;
                break;
            }
            default: break; /* other keys: accepted, not modelled */
            }
            i = (uint16_t)(i + 4u + vs);
        }
        return true;
    default:
        return true;
    }
}

static void handle_frame(ublox_model *m, uint64_t now_us)
{
    uint8_t cls = m->rx[2], id = m->rx[3];
    uint16_t len = rd16(m->rx + 4);
    uint8_t a, b;
    ubx_ck(m->rx + 2, 4u + len, &a, &b);
    if (a != m->rx[6 + len] || b != m->rx[7 + len]) {
        m->rx_bad_checksum++;
        return; /* the receiver ignores a frame with a bad checksum */
    }
    if (cls != UBX_CFG || m->nmea_only) {
        return;
    }
    bool ok = apply_cfg(m, id, m->rx + 6, len);
    uint8_t ack[2] = {cls, id};
    send_ubx(m, now_us, UBX_ACK, ok ? 0x01u : 0x00u, ack, 2);
    if (ok) {
        m->cfg_acked++;
    } else {
        m->cfg_naked++;
        m->pending_baud = 0;
    }
}

void ublox_rx(ublox_model *m, uint64_t now_us, const uint8_t *b, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t c = b[i];
        if (m->rx_n == 0) {
            if (c == UBX_SYNC1) {
                m->rx[m->rx_n++] = c;
            }
            continue;
        }
        if (m->rx_n == 1) {
            if (c == UBX_SYNC2) {
                m->rx[m->rx_n++] = c;
            } else {
                m->rx_n = c == UBX_SYNC1 ? 1u : 0u;
            }
            continue;
        }
        m->rx[m->rx_n++] = c;
        if (m->rx_n == 6) {
            uint16_t len = rd16(m->rx + 4);
            if (len > sizeof m->rx - 8u) {
                m->rx_n = 0;
                continue;
            }
            m->rx_need = (uint16_t)(8u + len);
        }
        if (m->rx_n >= 6 && m->rx_n == m->rx_need) {
            handle_frame(m, now_us);
            m->rx_n = 0;
        }
    }
}

void ublox_after_drain(ublox_model *m)
{
    if (m->pending_baud && uart_wire_pending(&m->out) == 0) {
        m->baud = m->pending_baud;
        m->pending_baud = 0;
        uart_wire_init(&m->out, m->baud, 10);
    }
}

/* Days since 1970-01-01 -> civil date (H. Hinnant's algorithm). */
static void civil_from_days(int64_t z, int *y, unsigned *mo, unsigned *d)
{
    z += 719468;
    int64_t era = (z >= 0 ? z : z - 146096) / 146097;
    unsigned doe = (unsigned)(z - era * 146097);
    unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    int64_t yy = (int64_t)yoe + era * 400;
    unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    unsigned mp = (5 * doy + 2) / 153;
    *d = doy - (153 * mp + 2) / 5 + 1;
    *mo = mp < 10 ? mp + 3 : mp - 9;
    *y = (int)(yy + (*mo <= 2));
}

static void nmea_send(ublox_model *m, uint64_t now_us, const char *body)
{
    char s[100];
    uint8_t x = 0;
    for (const char *p = body; *p; p++) {
        x ^= (uint8_t)*p;
    }
    if (m->bad_checksum) {
        x ^= 0x5Au;
    }
    int n = snprintf(s, sizeof s, "$%s*%02X\r\n", body, x);
    if (n > 0 && (size_t)n < sizeof s) {
        uart_wire_send(&m->out, now_us, (const uint8_t *)s, (size_t)n);
        m->nmea_sent++;
    }
}

static void fmt_latlon(char *dst, size_t cap, double deg, int lon)
{
    char hemi = lon ? (deg >= 0 ? 'E' : 'W') : (deg >= 0 ? 'N' : 'S');
    double a = fabs(deg);
    int d = (int)a;
    double min = (a - d) * 60.0;
    if (lon) {
        snprintf(dst, cap, "%03d%08.5f,%c", d, min, hemi);
    } else {
        snprintf(dst, cap, "%02d%08.5f,%c", d, min, hemi);
    }
}

static void emit_epoch(ublox_model *m, uint64_t t_us, const ublox_truth *tr)
{
    /* error process update over one epoch */
    double dt = m->meas_ms / 1000.0;
    double phi = exp(-dt / m->tau_s);
    double q = sqrt(1.0 - phi * phi);
    m->err_n = phi * m->err_n + q * m->sigma_h * sim_rng_normal(&m->rng);
    m->err_e = phi * m->err_e + q * m->sigma_h * sim_rng_normal(&m->rng);
    m->err_d = phi * m->err_d + q * m->sigma_v * sim_rng_normal(&m->rng);
    double vn = tr->vel_ned[0] + m->sigma_vel * sim_rng_normal(&m->rng);
    double ve = tr->vel_ned[1] + m->sigma_vel * sim_rng_normal(&m->rng);
    double vd = tr->vel_ned[2] + m->sigma_vel * sim_rng_normal(&m->rng);
    double n_m = m->err_n + m->glitch_n, e_m = m->err_e + m->glitch_e;
    double lat = tr->lat_deg + n_m / 111319.49;
    double lon = tr->lon_deg + e_m / (111319.49 * cos(tr->lat_deg * SIM_PI / 180.0));
    double h = tr->height_m - m->err_d;
    bool fix = !m->no_fix;

    /* time: the epoch's UTC time from the fixed start date plus board time */
    uint64_t ms_total = (uint64_t)GPS_START_SOD * 1000u + t_us / 1000u;
    uint64_t days = ms_total / 86400000u;
    uint32_t ms_of_day = (uint32_t)(ms_total % 86400000u);
    int64_t unix_days = START_UNIX_DAYS + (int64_t)days;
    int year;
    unsigned mon, day;
    civil_from_days(unix_days, &year, &mon, &day);
    uint64_t gps_days = (uint64_t)(unix_days - GPS_EPOCH_UNIX_DAYS);
    /* GPS time runs GPS_LEAP_S ahead of UTC: adding it to the milliseconds
     * of the week carries into the next day (and week) as the clock does. */
    uint32_t itow = (uint32_t)(((gps_days % 7u) * 86400000u + ms_of_day + GPS_LEAP_S * 1000u) % 604800000u);
    unsigned hh = ms_of_day / 3600000u, mm = (ms_of_day / 60000u) % 60u, ss = (ms_of_day / 1000u) % 60u;
    unsigned cs = (ms_of_day % 1000u) / 10u;

    if (m->out_ubx && m->pvt_rate && (m->epoch_count % m->pvt_rate) == 0) {
        uint8_t p[UBX_NAV_PVT_LEN];
        memset(p, 0, sizeof p);
        wr32(p + 0, itow);
        wr16(p + 4, (uint16_t)year);
        p[6] = (uint8_t)mon;
        p[7] = (uint8_t)day;
        p[8] = (uint8_t)hh;
        p[9] = (uint8_t)mm;
        p[10] = (uint8_t)ss;
        p[11] = 0x07; /* validDate | validTime | fullyResolved */
        wr32(p + 12, 20);             /* tAcc ns */
        /* nano: the UTC fraction of the second (epochs fall on whole ms) */
        wr32(p + 16, (ms_of_day % 1000u) * 1000000u);
        p[20] = fix ? 3u : 0u;        /* fixType 3D */
        p[21] = fix ? 0x01u : 0u;     /* gnssFixOK */
        p[22] = 0xE0;                 /* flags2: confirmedAvai|Date|Time */
        p[23] = fix ? 14u : 2u;       /* numSV */
        wr32(p + 24, (uint32_t)(int32_t)lrint(lon * 1e7));
        wr32(p + 28, (uint32_t)(int32_t)lrint(lat * 1e7));
        wr32(p + 32, (uint32_t)(int32_t)lrint(h * 1000.0));
        wr32(p + 36, (uint32_t)(int32_t)lrint((h - m->geoid_sep_m) * 1000.0));
        wr32(p + 40, fix ? (uint32_t)lrint(m->sigma_h * 1500.0) : 4294967295u);
        wr32(p + 44, fix ? (uint32_t)lrint(m->sigma_v * 1500.0) : 4294967295u);
        wr32(p + 48, (uint32_t)(int32_t)lrint(vn * 1000.0));
        wr32(p + 52, (uint32_t)(int32_t)lrint(ve * 1000.0));
        wr32(p + 56, (uint32_t)(int32_t)lrint(vd * 1000.0));
        double gs = sqrt(vn * vn + ve * ve);
        wr32(p + 60, (uint32_t)(int32_t)lrint(gs * 1000.0));
        double head = atan2(ve, vn) * 180.0 / SIM_PI;
        if (head < 0) {
            head += 360.0;
        }
        wr32(p + 64, (uint32_t)(int32_t)lrint(head * 1e5));
        wr32(p + 68, (uint32_t)lrint(m->sigma_vel * 1500.0 + 50.0));
        wr32(p + 72, 18000000u);      /* headAcc 180 deg: heading not meaningful at hover */
        wr16(p + 76, fix ? 130u : 9999u); /* pDOP 1.30 */
        send_ubx(m, t_us, UBX_NAV, UBX_NAV_PVT, p, UBX_NAV_PVT_LEN);
        m->pvt_sent++;
    }
    if (m->out_nmea) {
        char la[24], lo[24], body[96];
        fmt_latlon(la, sizeof la, lat, 0);
        fmt_latlon(lo, sizeof lo, lon, 1);
        snprintf(body, sizeof body, "GNGGA,%02u%02u%02u.%02u,%s,%s,%u,%02u,0.9,%.1f,M,%.1f,M,,", hh, mm, ss, cs, la,
                 lo, fix ? 1u : 0u, fix ? 14u : 0u, h - m->geoid_sep_m, m->geoid_sep_m);
        nmea_send(m, t_us, body);
        double gs_kn = sqrt(vn * vn + ve * ve) * 1.943844;
        double course = atan2(ve, vn) * 180.0 / SIM_PI;
        if (course < 0) {
            course += 360.0;
        }
        snprintf(body, sizeof body, "GNRMC,%02u%02u%02u.%02u,%c,%s,%s,%.3f,%.2f,%02u%02u%02d,,,%c,V", hh, mm, ss, cs,
                 fix ? 'A' : 'V', la, lo, gs_kn, course, day, mon, year % 100, fix ? 'A' : 'N');
        nmea_send(m, t_us, body);
    }
    m->epoch_count++;
}

void ublox_tick(ublox_model *m, uint64_t now_us, const ublox_truth *t)
{
    ublox_after_drain(m);
    while (m->next_epoch_us <= now_us) {
        uint64_t te = m->next_epoch_us;
        m->next_epoch_us += (uint64_t)m->meas_ms * 1000u;
        if (!m->silent) {
            emit_epoch(m, te, t);
        }
    }
}
