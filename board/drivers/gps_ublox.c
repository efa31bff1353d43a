/*
 * u-blox receiver: configuration, UBX and NMEA parsing; see gps_ublox.h.
 */
#include "gps_ublox.h"

#include <math.h>
#include <string.h>

/* ---- UBX framing ----------------------------------------------------------- */

void gps_ubx_checksum(const uint8_t *b, size_t n, uint8_t *ck_a, uint8_t *ck_b)
{
    /* 8-bit Fletcher over class, id, length and payload (UBX protocol spec,
     * "UBX Checksum"). */
    uint8_t a = 0, c = 0;
    for (size_t i = 0; i < n; i++) {
        a = (uint8_t)(a + b[i]);
        c = (uint8_t)(c + a);
    }
    *ck_a = a;
    *ck_b = c;
}

size_t gps_ubx_frame(uint8_t cls, uint8_t id, const uint8_t *payload, uint16_t len, uint8_t *out,
                     size_t cap)
{
    size_t total = (size_t)len + 8u;
    if (total > cap || (payload == NULL && len > 0)) {
        return 0;
    }
    out[0] = GPS_UBX_SYNC1;
    out[1] = GPS_UBX_SYNC2;
    out[2] = cls;
    out[3] = id;
    out[4] = (uint8_t)(len & 0xFFu);
    out[5] = (uint8_t)(len >> 8);
    if (len > 0) {
        memcpy(out + 6, payload, len);
    }
    gps_ubx_checksum(out + 2, (size_t)len + 4u, &out[6 + len], &out[7 + len]);
    return total;
}

/* ---- little-endian helpers ---------------------------------------------------- */

static uint16_t le16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static int32_t le32s(const uint8_t *p) { return (int32_t)le32(p); }
static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static void put32(uint8_t *p, uint32_t v)
{
    for (unsigned i = 0; i < 4; i++) {
        p[i] = (uint8_t)(v >> (8u * i));
    }
}

/* ---- configuration messages ---------------------------------------------------- */

/* M8 UBX-CFG-PRT for UART1: 8N1 at `baud`, in UBX+NMEA, out UBX only (the
 * NMEA fallback is for receivers that never took this). */
static size_t build_cfg_prt(uint32_t baud, uint8_t *out, size_t cap)
{
    uint8_t p[20];
    memset(p, 0, sizeof p);
    p[0] = 1;                  /* portID: UART1 */
    put32(p + 4, 0x000008C0u); /* mode: charLen 8 bit (bits 7:6 = 11), parity none (bits 11:9 = 100), 1 stop */
    put32(p + 8, baud);
    put16(p + 12, 0x0003u);    /* inProtoMask: UBX | NMEA */
    put16(p + 14, 0x0001u);    /* outProtoMask: UBX */
    return gps_ubx_frame(GPS_UBX_CLASS_CFG, GPS_UBX_ID_CFG_PRT, p, sizeof p, out, cap);
}

static size_t build_cfg_rate(uint16_t rate_hz, uint8_t *out, size_t cap)
{
    uint8_t p[6];
    put16(p, (uint16_t)(1000u / rate_hz)); /* measRate, ms */
    put16(p + 2, 1u);                      /* navRate: every measurement */
    put16(p + 4, 1u);                      /* timeRef: GPS time */
    return gps_ubx_frame(GPS_UBX_CLASS_CFG, GPS_UBX_ID_CFG_RATE, p, sizeof p, out, cap);
}

static size_t build_cfg_msg_pvt(uint8_t *out, size_t cap)
{
    uint8_t p[3] = {GPS_UBX_CLASS_NAV, GPS_UBX_ID_NAV_PVT, 1u}; /* every solution, current port */
    return gps_ubx_frame(GPS_UBX_CLASS_CFG, GPS_UBX_ID_CFG_MSG, p, sizeof p, out, cap);
}

/* M9/M10 configuration keys (interface description, "Configuration
 * interface"); bits 30:28 of a key give its value size. */
#define KEY_UART1_BAUDRATE 0x40520001u   /* U4 */
#define KEY_UART1INPROT_UBX 0x10730001u  /* L */
#define KEY_UART1INPROT_NMEA 0x10730002u /* L */
#define KEY_UART1OUTPROT_UBX 0x10740001u /* L */
#define KEY_UART1OUTPROT_NMEA 0x10740002u /* L */
#define KEY_RATE_MEAS 0x30210001u        /* U2, ms */
#define KEY_RATE_NAV 0x30210002u         /* U2 */
#define KEY_MSGOUT_NAV_PVT_UART1 0x20910007u /* U1 */

static size_t valset_key(uint8_t *p, uint32_t key, uint32_t val)
{
    put32(p, key);
    unsigned size_code = (key >> 28) & 0x7u;
    size_t n = size_code == 4u ? 4u : (size_code == 3u ? 2u : 1u);
    for (size_t i = 0; i < n; i++) {
        p[4 + i] = (uint8_t)(val >> (8u * i));
    }
    return 4u + n;
}

static size_t build_valset(uint32_t baud, uint16_t rate_hz, uint8_t *out, size_t cap)
{
    uint8_t p[64];
    size_t n = 0;
    p[n++] = 0x00; /* version */
    p[n++] = 0x03; /* layers: RAM | BBR */
    p[n++] = 0x00;
    p[n++] = 0x00;
    n += valset_key(p + n, KEY_UART1_BAUDRATE, baud);
    n += valset_key(p + n, KEY_UART1INPROT_UBX, 1);
    n += valset_key(p + n, KEY_UART1INPROT_NMEA, 1);
    n += valset_key(p + n, KEY_UART1OUTPROT_UBX, 1);
    n += valset_key(p + n, KEY_UART1OUTPROT_NMEA, 0);
    n += valset_key(p + n, KEY_RATE_MEAS, 1000u / rate_hz);
    n += valset_key(p + n, KEY_RATE_NAV, 1);
    n += valset_key(p + n, KEY_MSGOUT_NAV_PVT_UART1, 1);
    return gps_ubx_frame(GPS_UBX_CLASS_CFG, GPS_UBX_ID_CFG_VALSET, p, (uint16_t)n, out, cap);
}

static void send(gps_dev *d, const uint8_t *b, size_t n)
{
    size_t k = d->cfg.uart->write(d->cfg.uart, b, n);
    if (k < n) {
        d->cnt.tx_short += (uint32_t)(n - k);
    }
}

/* Port/baud settings, sent at the baud the receiver is at now. */
static void send_port_config(gps_dev *d)
{
    uint8_t f[96];
    size_t n = d->cfg.generation == GPS_GEN_M8 ? build_cfg_prt(d->cfg.baud, f, sizeof f)
                                                : build_valset(d->cfg.baud, d->cfg.rate_hz, f, sizeof f);
    send(d, f, n);
}

/* Rate and message settings, sent at the working baud. */
static void send_rate_config(gps_dev *d)
{
    uint8_t f[96];
    if (d->cfg.generation == GPS_GEN_M8) {
        send(d, f, build_cfg_rate(d->cfg.rate_hz, f, sizeof f));
        send(d, f, build_cfg_msg_pvt(f, sizeof f));
    } else {
        send(d, f, build_valset(d->cfg.baud, d->cfg.rate_hz, f, sizeof f));
    }
}

/* ---- init ------------------------------------------------------------------------ */

void gps_init(gps_dev *d, const gps_cfg *cfg, uint32_t now_us)
{
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    if (d->cfg.generation > GPS_GEN_NONE) {
        d->cfg.generation = GPS_GEN_M9_M10;
    }
    if (d->cfg.initial_baud == 0) {
        d->cfg.initial_baud = d->cfg.generation == GPS_GEN_M8 ? 9600u : 38400u;
    }
    if (d->cfg.baud == 0) {
        d->cfg.baud = 115200u;
    }
    if (d->cfg.rate_hz == 0 || d->cfg.rate_hz > 25u) {
        d->cfg.rate_hz = 10;
    }
    if (d->cfg.timeout_us == 0) {
        d->cfg.timeout_us = 1000000u;
    }
    d->start_at_initial = true;
    d->t_cstate_us = now_us;
    d->t_last_msg_us = now_us;
    d->t_valid_us = now_us;
    d->health = DRV_HEALTH_INIT;
    if (d->cfg.uart == NULL) {
        d->health = DRV_HEALTH_ABSENT; /* not wired on this board */
        d->cstate = GPS_CFG_ST_RUN;
        return;
    }
    if (d->cfg.generation == GPS_GEN_NONE) {
        d->cfg.uart->configure(d->cfg.uart, d->cfg.baud, HAL_PARITY_NONE, 1);
        d->cstate = GPS_CFG_ST_RUN;
    } else {
        d->cstate = GPS_CFG_ST_START;
    }
}

/* ---- NAV-PVT ----------------------------------------------------------------------- */

static void decode_nav_pvt(gps_dev *d, const uint8_t *p, uint32_t now_us)
{
    /* UBX-NAV-PVT payload offsets (protocol specification, UBX-NAV-PVT). */
    gps_sample *s = &d->sample;
    s->t_us = now_us;
    s->itow_ms = le32(p + 0);
    s->year = le16(p + 4);
    s->month = p[6];
    s->day = p[7];
    s->hour = p[8];
    s->minute = p[9];
    s->second = p[10];
    s->valid = p[11];
    s->fix_type = p[20] <= 5u ? p[20] : 0u;
    s->flags = p[21];
    s->num_sv = p[23];
    s->lon = le32s(p + 24);
    s->lat = le32s(p + 28);
    s->height = le32s(p + 32);
    s->hmsl = le32s(p + 36);
    s->h_acc = le32(p + 40);
    s->v_acc = le32(p + 44);
    s->vel_n = le32s(p + 48);
    s->vel_e = le32s(p + 52);
    s->vel_d = le32s(p + 56);
    s->s_acc = le32(p + 68);
    s->pdop = le16(p + 76);
    s->source = GPS_SRC_UBX;
    d->cnt.nav_pvt++;
    d->pvt_seen = true;
    d->t_last_pvt_us = now_us;
}

/* ---- NMEA ----------------------------------------------------------------------------- */

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

/* Parses [-]digits[.digits] (the whole field) into value * 10^frac, rounding
 * extra fraction digits away. false on an empty or malformed field. */
static bool parse_fixed(const char *f, unsigned frac, int64_t *out)
{
    bool neg = false;
    if (*f == '-') {
        neg = true;
        f++;
    }
    if (*f == '\0') {
        return false;
    }
    int64_t v = 0;
    unsigned nd = 0;
    while (*f >= '0' && *f <= '9') {
        if (++nd > 12u) return false;
        v = v * 10 + (*f++ - '0');
    }
    unsigned fd = 0;
    bool round_up = false;
    if (*f == '.') {
        f++;
        while (*f >= '0' && *f <= '9') {
            if (fd < frac) {
                v = v * 10 + (*f - '0');
                fd++;
            } else if (fd == frac) {
                round_up = *f >= '5';
                fd++;
            }
            f++;
        }
    }
    if (*f != '\0' || (nd == 0 && fd == 0)) {
        return false;
    }
    for (unsigned i = fd > frac ? frac : fd; i < frac; i++) {
        v *= 10;
    }
    if (round_up) {
        v++;
    }
    *out = neg ? -v : v;
    return true;
}

/* ddmm.mmmmmm / dddmm.mmmmmm plus hemisphere -> 1e-7 degrees (1e-6 minute
 * is 1.7e-8 degree: below the output's resolution). */
static bool parse_angle(const char *f, const char *hemi, int32_t max_deg, int32_t *out)
{
    int64_t x;
    if (!parse_fixed(f, 6, &x) || x < 0) {
        return false;
    }
    int64_t deg = x / 100000000;         /* 100 minutes * 1e6 */
    int64_t min_e6 = x % 100000000;      /* minutes * 1e6 */
    if (min_e6 >= 60000000 || deg > max_deg) {
        return false;
    }
    int64_t v = deg * 10000000 + (min_e6 + 3) / 6; /* minutes / 60 in 1e-7 deg, rounded */
    if (v > (int64_t)max_deg * 10000000) {
        return false;
    }
    if (hemi[0] == 'S' || hemi[0] == 'W') {
        v = -v;
    } else if (hemi[0] != 'N' && hemi[0] != 'E') {
        return false;
    }
    if (hemi[1] != '\0') {
        return false;
    }
    *out = (int32_t)v;
    return true;
}

/* hhmmss[.sss] -> fields and ms of day. */
static bool parse_time(const char *f, gps_sample *s)
{
    int64_t t;
    if (!parse_fixed(f, 3, &t) || t < 0) {
        return false;
    }
    int64_t hms = t / 1000, ms = t % 1000;
    int64_t hh = hms / 10000, mm = (hms / 100) % 100, ss = hms % 100;
    if (hh > 23 || mm > 59 || ss > 60) {
        return false;
    }
    s->hour = (uint8_t)hh;
    s->minute = (uint8_t)mm;
    s->second = (uint8_t)ss;
    s->itow_ms = (uint32_t)(((hh * 60 + mm) * 60 + ss) * 1000 + ms);
    return true;
}

#define NMEA_MAX_FIELDS 20

/* Splits in place on ','; returns the field count. */
static unsigned split(char *body, char **fields)
{
    unsigned n = 0;
    fields[n++] = body;
    for (char *p = body; *p; p++) {
        if (*p == ',') {
            *p = '\0';
            if (n == NMEA_MAX_FIELDS) {
                return n + 1u; /* too many: caller rejects */
            }
            fields[n++] = p + 1;
        }
    }
    return n;
}

static bool nmea_gga(gps_dev *d, char **f, unsigned n, uint32_t now_us)
{
    if (n < 15) {
        return false;
    }
    gps_sample *a = &d->nmea_acc;
    int64_t q, sv, hdop, alt, sep;
    if (!parse_fixed(f[6], 0, &q) || q < 0 || q > 8) {
        return false;
    }
    if (!parse_time(f[1], a)) {
        return false;
    }
    a->valid |= 0x02u; /* validTime */
    a->num_sv = (parse_fixed(f[7], 0, &sv) && sv >= 0 && sv < 256) ? (uint8_t)sv : 0u;
    a->pdop = (parse_fixed(f[8], 2, &hdop) && hdop >= 0 && hdop < 65535) ? (uint16_t)hdop : 9999u;
    bool fix = q >= 1 && q <= 5;
    if (q >= 1 && q <= 6) { /* a fix or dead reckoning: a position */
        if (!parse_angle(f[2], f[3], 90, &a->lat) || !parse_angle(f[4], f[5], 180, &a->lon)) {
            return false;
        }
    }
    bool have_alt = parse_fixed(f[9], 3, &alt) && f[10][0] == 'M';
    if (have_alt) {
        a->hmsl = (int32_t)alt;
        a->height = (parse_fixed(f[11], 3, &sep) && f[12][0] == 'M') ? (int32_t)(alt + sep) : (int32_t)alt;
    }
    if (q == 6) {
        a->fix_type = 1; /* dead reckoning */
    } else if (fix) {
        a->fix_type = have_alt ? 3u : 2u;
    } else {
        a->fix_type = 0;
    }
    a->flags = fix ? 0x01u : 0x00u; /* gnssFixOK */
    a->source = GPS_SRC_NMEA;
    a->h_acc = a->v_acc = a->s_acc = UINT32_MAX; /* NMEA GGA/RMC carry no accuracy */
    a->t_us = now_us;
    if (!d->nmea_have_rmc) {
        a->vel_n = a->vel_e = a->vel_d = 0;
    }
    return true;
}

static bool nmea_rmc(gps_dev *d, char **f, unsigned n)
{
    if (n < 12) {
        return false;
    }
    gps_sample *a = &d->nmea_acc;
    if (f[2][0] != 'A' && f[2][0] != 'V') {
        return false;
    }
    int64_t date;
    if (f[9][0] != '\0') {
        if (!parse_fixed(f[9], 0, &date) || date < 10100 || date > 311299) {
            return false;
        }
        a->day = (uint8_t)(date / 10000);
        a->month = (uint8_t)((date / 100) % 100);
        int64_t yy = date % 100;
        a->year = (uint16_t)(yy < 80 ? 2000 + yy : 1900 + yy); /* NMEA carries two digits */
        if (a->day < 1 || a->day > 31 || a->month < 1 || a->month > 12) {
            return false;
        }
        a->valid |= 0x01u; /* validDate */
    }
    int64_t kn_e3 = 0, crs_e2 = 0;
    if (f[2][0] == 'A' && parse_fixed(f[7], 3, &kn_e3) && kn_e3 >= 0) {
        /* single precision: the FPU does it, and mm/s needs 7 digits at most */
        float v = (float)kn_e3 * 0.514444f; /* knots*1e3 -> mm/s */
        float c = parse_fixed(f[8], 2, &crs_e2) ? (float)crs_e2 * (0.01f * 3.14159265f / 180.0f) : 0.0f;
        a->vel_n = (int32_t)lroundf(v * cosf(c));
        a->vel_e = (int32_t)lroundf(v * sinf(c));
        a->vel_d = 0;
        d->nmea_have_rmc = true;
    }
    return true;
}

/* Counts a failure under its counter, or as ubx_long_noise when the failed
 * unit began inside the bytes a long header announced (most likely that
 * frame's payload, which the parser rescans because it cannot check it). */
static void count_err(gps_dev *d, uint32_t *counter)
{
    if (d->quiet && (int32_t)(d->quiet_end - d->unit_pos) > 0) {
        d->cnt.ubx_long_noise++;
    } else {
        (*counter)++;
    }
}

/* Judges one sentence (without '$', CR, LF); true if a sample completed. */
static bool nmea_sentence(gps_dev *d, uint32_t now_us)
{
    char *s = d->nmea;
    size_t len = d->nmea_n;
    s[len] = '\0';
    if (len < 9 || s[len - 3] != '*') {
        count_err(d, &d->cnt.nmea_malformed);
        return false;
    }
    int h1 = hexval(s[len - 2]), h2 = hexval(s[len - 1]);
    if (h1 < 0 || h2 < 0) {
        count_err(d, &d->cnt.nmea_malformed);
        return false;
    }
    uint8_t x = 0;
    for (size_t i = 0; i < len - 3; i++) {
        x ^= (uint8_t)s[i];
    }
    if (x != (uint8_t)(h1 * 16 + h2)) {
        count_err(d, &d->cnt.nmea_bad_checksum);
        return false;
    }
    s[len - 3] = '\0';
    char *f[NMEA_MAX_FIELDS];
    unsigned n = split(s, f);
    if (n > NMEA_MAX_FIELDS) {
        count_err(d, &d->cnt.nmea_malformed);
        return false;
    }
    size_t al = strlen(f[0]);
    if (al != 5) {
        d->cnt.nmea_other++;
        return false;
    }
    const char *type = f[0] + 2;
    bool ok;
    bool emit = false;
    if (strcmp(type, "GGA") == 0) {
        ok = nmea_gga(d, f, n, now_us);
        emit = ok;
    } else if (strcmp(type, "RMC") == 0) {
        ok = nmea_rmc(d, f, n);
    } else {
        d->cnt.nmea_other++;
        return false;
    }
    if (!ok) {
        count_err(d, &d->cnt.nmea_malformed);
        return false;
    }
    d->cnt.nmea_ok++;
    d->t_last_msg_us = now_us;
    bool ubx_live = d->pvt_seen && drv_elapsed_us(now_us, d->t_last_pvt_us) < CFG_GPS_UBX_PREFERRED_US;
    if (emit && !ubx_live) {
        d->sample = d->nmea_acc;
        return true;
    }
    return false;
}

/* ---- byte parser ------------------------------------------------------------------------ */

typedef enum { B_CONT, B_FAIL, B_SAMPLE } byte_result;

/* A frame or a sentence starts at stream position pos. */
static void start_unit(gps_dev *d, uint32_t pos)
{
    if (d->quiet && (int32_t)(d->quiet_end - pos) <= 0) {
        d->quiet = false; /* past the announced bytes: positions may wrap later */
    }
    d->unit_pos = pos;
}

static void start_ubx(gps_dev *d, uint32_t pos)
{
    start_unit(d, pos);
    d->pstate = GPS_P_UBX_SYNC2;
    d->frame[0] = GPS_UBX_SYNC1;
    d->frame_n = 1;
}

static void start_nmea(gps_dev *d, uint32_t pos)
{
    start_unit(d, pos);
    d->pstate = GPS_P_NMEA;
    d->nmea_n = 0;
}

/* Judges a complete UBX header (class, id, length); B_FAIL if the frame
 * cannot be what it says. */
static byte_result ubx_header(gps_dev *d)
{
    uint8_t cls = d->head[0], id = d->head[1];
    d->ubx_len = le16(d->head + 2);
    d->ubx_n = 0;
    bool pvt = cls == GPS_UBX_CLASS_NAV && id == GPS_UBX_ID_NAV_PVT;
    bool ack = cls == GPS_UBX_CLASS_ACK && (id == GPS_UBX_ID_ACK_ACK || id == GPS_UBX_ID_ACK_NAK);
    if ((pvt && d->ubx_len != GPS_UBX_NAV_PVT_LEN) || (ack && d->ubx_len != 2u)) {
        count_err(d, &d->cnt.ubx_bad_length);
        return B_FAIL;
    }
    if (d->ubx_len > CFG_GPS_UBX_MAX_PAYLOAD) {
        /* Cannot be stored, so its checksum cannot be checked nor its
         * bytes rescanned later: rescan them now, quietly up to where the
         * frame says it ends. */
        count_err(d, &d->cnt.ubx_long);
        uint32_t end = d->unit_pos + 8u + d->ubx_len;
        if (!d->quiet || (int32_t)(end - d->quiet_end) > 0) {
            d->quiet_end = end;
        }
        d->quiet = true;
        return B_FAIL;
    }
    gps_ubx_checksum(d->head, 4, &d->ck_a, &d->ck_b);
    d->ck_n = 0;
    d->pstate = d->ubx_len > 0 ? GPS_P_UBX_PAYLOAD : GPS_P_UBX_CK;
    return B_CONT;
}

static byte_result parse_byte(gps_dev *d, uint8_t b, uint32_t pos, uint32_t now_us)
{
    switch (d->pstate) {
    case GPS_P_IDLE:
        if (b == GPS_UBX_SYNC1) {
            start_ubx(d, pos);
        } else if (b == '$') {
            start_nmea(d, pos);
        }
        return B_CONT;
    case GPS_P_UBX_SYNC2:
        if (b == GPS_UBX_SYNC2) {
            d->frame[1] = b;
            d->frame_n = 2;
            d->head_n = 0;
            d->pstate = GPS_P_UBX_HEAD;
        } else if (b == GPS_UBX_SYNC1) {
            start_ubx(d, pos);
        } else if (b == '$') {
            start_nmea(d, pos);
        } else {
            d->pstate = GPS_P_IDLE;
        }
        return B_CONT;
    case GPS_P_UBX_HEAD:
        d->head[d->head_n++] = b;
        d->frame[d->frame_n++] = b;
        return d->head_n < 4 ? B_CONT : ubx_header(d);
    case GPS_P_UBX_PAYLOAD:
        d->ck_a = (uint8_t)(d->ck_a + b);
        d->ck_b = (uint8_t)(d->ck_b + d->ck_a);
        d->frame[d->frame_n++] = b; /* fits: ubx_header refused longer frames */
        if (++d->ubx_n == d->ubx_len) {
            d->pstate = GPS_P_UBX_CK;
        }
        return B_CONT;
    case GPS_P_UBX_CK:
        d->ck_rx[d->ck_n++] = b;
        if (d->ck_n < 2) {
            return B_CONT;
        }
        d->pstate = GPS_P_IDLE;
        if (d->ck_rx[0] != d->ck_a || d->ck_rx[1] != d->ck_b) {
            count_err(d, &d->cnt.ubx_bad_checksum);
            return B_FAIL;
        }
        d->cnt.ubx_ok++;
        d->t_last_msg_us = now_us;
        if (d->head[0] == GPS_UBX_CLASS_NAV && d->head[1] == GPS_UBX_ID_NAV_PVT) {
            decode_nav_pvt(d, d->frame + 6, now_us);
            return B_SAMPLE;
        }
        if (d->head[0] == GPS_UBX_CLASS_ACK && d->frame[6] == GPS_UBX_CLASS_CFG) {
            if (d->head[1] == GPS_UBX_ID_ACK_ACK) {
                d->cnt.acks++;
            } else if (d->head[1] == GPS_UBX_ID_ACK_NAK) {
                d->cnt.naks++;
            }
        }
        return B_CONT;
    case GPS_P_NMEA:
        if (b == '\r' || b == '\n') {
            d->pstate = GPS_P_IDLE;
            return nmea_sentence(d, now_us) ? B_SAMPLE : B_CONT;
        }
        if (b == '$' || b < 0x20u || b > 0x7Eu || d->nmea_n >= CFG_GPS_NMEA_MAX - 3u) {
            count_err(d, &d->cnt.nmea_malformed);
            d->pstate = GPS_P_IDLE;
            if (b == '$') {
                start_nmea(d, pos);
            } else if (b == GPS_UBX_SYNC1) {
                start_ubx(d, pos);
            }
            return B_CONT;
        }
        d->nmea[d->nmea_n++] = (char)b;
        return B_CONT;
    }
    return B_CONT;
}

/* A UBX frame failed: its bytes after the first sync byte (and its
 * checksum bytes if it got that far) go back in front of what is still
 * unparsed. They are the stream stretch just before the rest of the
 * rescan (or in[in_p]), so the rescan stays contiguous. It never
 * overflows: a frame is at most sizeof d->rescan - 1 bytes after its sync,
 * and a frame that began inside the rescan leaves less of it. */
static void rescan_failed(gps_dev *d)
{
    uint8_t tmp[sizeof d->rescan];
    size_t tn = 0;
    for (size_t k = 1; k < d->frame_n && tn < sizeof tmp; k++) {
        tmp[tn++] = d->frame[k];
    }
    if (d->pstate == GPS_P_IDLE) { /* failed at the checksum: its bytes too */
        for (size_t k = 0; k < d->ck_n && tn < sizeof tmp; k++) {
            tmp[tn++] = d->ck_rx[k];
        }
    }
    while (d->rs_p < d->rs_n && tn < sizeof tmp) {
        tmp[tn++] = d->rescan[d->rs_p++];
    }
    memcpy(d->rescan, tmp, tn);
    d->rs_n = (uint16_t)tn;
    d->rs_p = 0;
    d->pstate = GPS_P_IDLE;
}

/* Parses what is pending (rescan first, then input) until a sample
 * completes (true) or nothing is left (false). */
static bool parse_pending(gps_dev *d)
{
    uint32_t t = d->in_t_us;
    for (;;) {
        uint8_t c;
        uint32_t pos;
        if (d->rs_p < d->rs_n) {
            pos = d->pos - (uint32_t)(d->rs_n - d->rs_p);
            c = d->rescan[d->rs_p++];
        } else if (d->in_p < d->in_n) {
            pos = d->pos++;
            c = d->in[d->in_p++];
        } else {
            return false;
        }
        byte_result r = parse_byte(d, c, pos, t);
        if (r == B_SAMPLE) {
            d->ever_valid = true;
            d->t_valid_us = t;
            return true;
        }
        if (r == B_FAIL) {
            rescan_failed(d);
        }
    }
}

size_t gps_backlog(const gps_dev *d)
{
    return (size_t)(d->rs_n - d->rs_p) + (size_t)(d->in_n - d->in_p);
}

unsigned gps_feed(gps_dev *d, const uint8_t *b, size_t n, uint32_t now_us)
{
    unsigned samples = 0;
    size_t i = 0;
    for (;;) {
        while (parse_pending(d)) {
            samples++;
        }
        if (i >= n) {
            return samples;
        }
        size_t m = n - i < sizeof d->in ? n - i : sizeof d->in;
        memcpy(d->in, b + i, m);
        d->in_n = (uint16_t)m;
        d->in_p = 0;
        d->in_t_us = now_us;
        i += m;
    }
}

/* ---- poll ---------------------------------------------------------------------------------- */

static void config_step(gps_dev *d, uint32_t now_us)
{
    const hal_stream *u = d->cfg.uart;
    switch (d->cstate) {
    case GPS_CFG_ST_START: {
        uint32_t b0 = d->start_at_initial ? d->cfg.initial_baud : d->cfg.baud;
        u->configure(u, b0, HAL_PARITY_NONE, 1);
        d->cnt.configs_sent++;
        d->tx_free_before = u->tx_free(u);
        d->tx_drained = false;
        send_port_config(d);
        d->cstate = GPS_CFG_ST_WAIT_TX;
        d->t_cstate_us = now_us;
        break;
    }
    case GPS_CFG_ST_WAIT_TX: {
        /* Wait until the ring is back to where it was before the port
         * configuration was queued (its bytes have left), then 10 ms more:
         * the last two characters on the wire (2 ms at 9600) and the
         * receiver applying the new baud. Give up waiting after 200 ms. */
        uint32_t el = drv_elapsed_us(now_us, d->t_cstate_us);
        if (!d->tx_drained && u->tx_free(u) >= d->tx_free_before) {
            d->tx_drained = true;
            d->t_drained_us = now_us;
        }
        bool go = d->tx_drained && drv_elapsed_us(now_us, d->t_drained_us) >= 10000u;
        if (go || el >= 200000u) {
            u->configure(u, d->cfg.baud, HAL_PARITY_NONE, 1);
            send_rate_config(d);
            d->cstate = GPS_CFG_ST_RUN;
            d->t_cstate_us = now_us;
        }
        break;
    }
    case GPS_CFG_ST_RUN:
        if (d->cfg.generation != GPS_GEN_NONE) {
            uint32_t since_msg = drv_elapsed_us(now_us, d->t_last_msg_us);
            uint32_t since_cfg = drv_elapsed_us(now_us, d->t_cstate_us);
            if (since_msg > CFG_GPS_CONFIG_RETRY_US && since_cfg > CFG_GPS_CONFIG_RETRY_US) {
                /* Rounds: configure from the power-on baud, configure from
                 * the working baud, listen at the power-on baud without
                 * configuring (a receiver that ignores UBX but talks NMEA). */
                d->round = (uint8_t)((d->round + 1u) % 3u);
                if (d->round == 2u) {
                    u->configure(u, d->cfg.initial_baud, HAL_PARITY_NONE, 1);
                    d->t_cstate_us = now_us;
                } else {
                    d->start_at_initial = d->round == 0u;
                    d->cstate = GPS_CFG_ST_START;
                }
            }
        }
        break;
    }
}

bool gps_poll(gps_dev *d, uint32_t now_us)
{
    if (d->cfg.uart == NULL) {
        return false;
    }
    config_step(d, now_us);
    /* What an earlier poll read but did not parse comes first (it stopped
     * at a solution); new bytes only once that is done. */
    bool fresh = parse_pending(d);
    if (!fresh && gps_backlog(d) == 0) {
        size_t n = d->cfg.uart->read(d->cfg.uart, d->in, sizeof d->in);
        d->in_n = (uint16_t)n;
        d->in_p = 0;
        d->in_t_us = now_us;
        fresh = parse_pending(d);
    }
    d->cnt.rx_overruns = hal_stream_rx_overruns(d->cfg.uart);
    if (fresh) {
        d->health = DRV_HEALTH_OK;
    } else if (drv_elapsed_us(now_us, d->t_valid_us) > d->cfg.timeout_us) {
        drv_health h = d->ever_valid ? DRV_HEALTH_STALE : DRV_HEALTH_ABSENT;
        if (h == DRV_HEALTH_STALE && d->health != DRV_HEALTH_STALE) {
            d->cnt.stale++;
        }
        d->health = h;
    }
    return fresh;
}

uint32_t gps_errors(const gps_dev *d)
{
    return d->cnt.ubx_bad_checksum + d->cnt.ubx_bad_length + d->cnt.nmea_bad_checksum +
           d->cnt.nmea_malformed + d->cnt.stale;
}
