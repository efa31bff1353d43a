/*
 * u-blox GNSS receiver on a UART: UBX NAV-PVT, with NMEA GGA/RMC fallback.
 *
 * References: u-blox 8 / M8 Receiver Description incl. Protocol
 * Specification (UBX-13003221), sections "UBX Protocol" (frame, checksum),
 * UBX-NAV-PVT, UBX-CFG-PRT, UBX-CFG-MSG, UBX-CFG-RATE, UBX-ACK; u-blox M10
 * SPG 5.10 Interface Description (UBX-21035062): UBX-CFG-VALSET and the
 * configuration keys CFG-UART1-BAUDRATE, CFG-UART1OUTPROT-*,
 * CFG-MSGOUT-UBX_NAV_PVT_UART1, CFG-RATE-MEAS; NMEA 0183 v4.10 GGA/RMC.
 *
 * Receiver configuration at start (cfg->generation picks the dialect):
 *  - GPS_GEN_M8 (legacy, u-blox 6/7/8): CFG-PRT (UART1 8N1 at cfg->baud,
 *    in UBX+NMEA, out UBX+NMEA), CFG-RATE (measRate 100 ms = 10 Hz,
 *    navRate 1, timeRef GPS), CFG-MSG NAV-PVT rate 1 on the current port;
 *  - GPS_GEN_M9_M10 (default; M9/M10 dropped most legacy CFG messages):
 *    one CFG-VALSET to RAM+BBR with the same settings as keys.
 * The driver sends the configuration at the receiver's power-on baud
 * (cfg->initial_baud), switches its own UART to cfg->baud once the bytes
 * have left the ring plus two character times, then repeats the rate and
 * message settings at the new baud. If no valid UBX or NMEA message arrives
 * within CFG_GPS_CONFIG_RETRY_US it moves to the next of three rounds:
 * configure from the power-on baud, configure from cfg->baud (a receiver
 * already switched), listen at the power-on baud without sending (an NMEA
 * receiver that ignores UBX); a round in which messages arrive is kept.
 *
 * Parsing: UBX frames (0xB5 0x62, class, id, u16 length, payload, Fletcher-8
 * CK_A CK_B over class..payload). A frame fails on a bad checksum, on a
 * length its class and id cannot have (NAV-PVT 92, ACK-ACK/NAK 2), or on a
 * length beyond CFG_GPS_UBX_MAX_PAYLOAD (such a frame cannot be checked,
 * so it cannot be trusted to end where it says: a NAV-PVT cut inside its
 * header reads as one). After any failure scanning resumes at the byte
 * after the failed frame's first sync byte, so a truncated frame costs only
 * itself. A long header is counted as ubx_long, not as an error (receivers
 * configured elsewhere send NAV-SAT, MON-VER); failures found inside the
 * bytes it announced are counted as ubx_long_noise, not as errors, since
 * they are most likely its payload. NMEA
 * sentences ($..GGA, $..RMC, any talker) are checked (XOR between '$' and
 * '*'); they produce samples (source = GPS_SRC_NMEA) only while no NAV-PVT
 * arrived for CFG_GPS_UBX_PREFERRED_US. No valid solution for
 * cfg->timeout_us -> STALE (ABSENT if nothing valid ever arrived).
 *
 * sample.t_us is the poll time at which the message's last byte was taken
 * from the ring (at most one main-loop pass after it arrived).
 *
 * One sample per poll: gps_poll stops parsing at a completed solution and
 * keeps the bytes after it (gps_backlog) for the next poll, so when several
 * NAV-PVT wait in the ring (a stalled loop) every one reaches the caller,
 * each with the time its bytes were read.
 *
 * NMEA samples fill what GGA and RMC carry and mark the rest: itow_ms is
 * UTC milliseconds of the day (NMEA has no GPS week time), pdop holds HDOP
 * (x100; GGA has no PDOP), h_acc/v_acc/s_acc are UINT32_MAX (unknown),
 * vel_n/vel_e come from RMC speed and course (vel_d 0), fix_type is FIX_3D
 * when GGA has a fix and an altitude (GGA cannot tell 2D from 3D better),
 * DEAD_RECKONING for quality 6; two-digit years 80-99 are 19xx.
 */
#ifndef GPS_UBLOX_H
#define GPS_UBLOX_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

#ifndef CFG_GPS_UBX_MAX_PAYLOAD
#define CFG_GPS_UBX_MAX_PAYLOAD 100u /* NAV-PVT is 92; longer frames are skipped, not stored */
#endif
#ifndef CFG_GPS_NMEA_MAX
#define CFG_GPS_NMEA_MAX 82u /* NMEA 0183: at most 82 characters including $ and CR LF */
#endif
#ifndef CFG_GPS_CONFIG_RETRY_US
#define CFG_GPS_CONFIG_RETRY_US 2000000u
#endif
#ifndef CFG_GPS_UBX_PREFERRED_US
#define CFG_GPS_UBX_PREFERRED_US 2000000u
#endif

#define GPS_UBX_SYNC1 0xB5u
#define GPS_UBX_SYNC2 0x62u
#define GPS_UBX_CLASS_NAV 0x01u
#define GPS_UBX_ID_NAV_PVT 0x07u
#define GPS_UBX_NAV_PVT_LEN 92u
#define GPS_UBX_CLASS_ACK 0x05u
#define GPS_UBX_ID_ACK_ACK 0x01u
#define GPS_UBX_ID_ACK_NAK 0x00u
#define GPS_UBX_CLASS_CFG 0x06u
#define GPS_UBX_ID_CFG_PRT 0x00u
#define GPS_UBX_ID_CFG_MSG 0x01u
#define GPS_UBX_ID_CFG_RATE 0x08u
#define GPS_UBX_ID_CFG_VALSET 0x8Au

typedef enum {
    GPS_GEN_M9_M10 = 0, /* CFG-VALSET */
    GPS_GEN_M8 = 1,     /* CFG-PRT / CFG-MSG / CFG-RATE */
    GPS_GEN_NONE = 2,   /* send nothing: receiver pre-configured, or NMEA-only */
} gps_generation;

typedef enum {
    GPS_SRC_UBX = 0, /* catalogue gps_source */
    GPS_SRC_NMEA = 1,
} gps_source;

typedef struct {
    const hal_stream *uart;  /* NULL: not wired (health ABSENT, poll does nothing) */
    gps_generation generation;
    uint32_t initial_baud; /* receiver power-on baud; 0 means 9600 (M8) / 38400 (M9/M10) */
    uint32_t baud;         /* working baud; 0 means 115200 */
    uint16_t rate_hz;      /* navigation rate; 0 means 10 */
    uint32_t timeout_us;   /* no valid solution for this long -> STALE; 0 means 1000000 */
} gps_cfg;

/* The catalogue's GPS message fields, in the same units. */
typedef struct {
    uint32_t t_us;
    uint32_t itow_ms;
    uint16_t year;
    uint8_t month, day, hour, minute, second;
    uint8_t valid;    /* NAV-PVT valid: bit0 validDate, bit1 validTime, bit2 fullyResolved */
    uint8_t fix_type; /* catalogue fix_type */
    uint8_t flags;    /* NAV-PVT flags: bit0 gnssFixOK */
    uint8_t num_sv;
    uint8_t source;   /* gps_source */
    int32_t lon, lat; /* 1e-7 deg */
    int32_t height;   /* mm above ellipsoid */
    int32_t hmsl;     /* mm above mean sea level */
    uint32_t h_acc, v_acc; /* mm */
    int32_t vel_n, vel_e, vel_d; /* mm/s */
    uint32_t s_acc;   /* mm/s */
    uint16_t pdop;    /* 0.01 */
} gps_sample;

typedef struct {
    uint32_t ubx_ok;          /* UBX frames with a good checksum */
    uint32_t nav_pvt;         /* NAV-PVT decoded */
    uint32_t ubx_bad_checksum;
    uint32_t ubx_bad_length;  /* known message with the wrong length */
    uint32_t ubx_long;        /* headers announcing more than CFG_GPS_UBX_MAX_PAYLOAD (not errors) */
    uint32_t ubx_long_noise;  /* failures inside the bytes a long header announced (not errors) */
    uint32_t nmea_ok;         /* GGA/RMC decoded */
    uint32_t nmea_bad_checksum;
    uint32_t nmea_malformed;  /* too long, bad field, missing '*' */
    uint32_t nmea_other;      /* valid sentences we do not use */
    uint32_t acks, naks;      /* UBX-ACK for our CFG messages */
    uint32_t configs_sent;    /* configuration rounds started */
    uint32_t stale;           /* transitions into STALE */
    uint32_t tx_short;        /* configuration bytes the TX ring could not take */
    uint32_t rx_overruns;     /* hal_stream_rx_overruns at the last poll */
} gps_counters;

typedef enum {
    GPS_CFG_ST_START = 0,
    GPS_CFG_ST_WAIT_TX,  /* port config queued at the initial baud; wait for it to leave */
    GPS_CFG_ST_RUN,      /* configured (or not configuring): parsing */
} gps_cfg_state;

typedef enum {
    GPS_P_IDLE = 0,
    GPS_P_UBX_SYNC2,
    GPS_P_UBX_HEAD,  /* class, id, len lo, len hi */
    GPS_P_UBX_PAYLOAD,
    GPS_P_UBX_CK,
    GPS_P_NMEA,
} gps_parse_state;

typedef struct {
    gps_cfg cfg;
    /* configuration */
    gps_cfg_state cstate;
    uint32_t t_cstate_us;
    uint32_t t_last_msg_us;  /* last valid message of any kind (for reconfiguration) */
    bool start_at_initial;   /* which baud the next configuration round starts from */
    uint8_t round;           /* 0, 1: configuration rounds; 2: listening at the power-on baud */
    size_t tx_free_before;   /* tx_free before the port configuration was queued */
    bool tx_drained;
    uint32_t t_drained_us;
    /* parser */
    gps_parse_state pstate;
    uint8_t head[4];
    uint8_t head_n;
    uint16_t ubx_len;
    uint16_t ubx_n;
    uint8_t ck_a, ck_b;
    uint8_t ck_rx[2];
    uint8_t ck_n;
    uint8_t frame[6 + CFG_GPS_UBX_MAX_PAYLOAD]; /* sync..payload of the frame being parsed */
    uint16_t frame_n;
    uint32_t unit_pos;  /* stream position of the frame's sync byte or the sentence's '$' */
    uint32_t quiet_end; /* stream position after the bytes a long header announced */
    bool quiet;         /* quiet_end is in force */
    /* Bytes read but not parsed yet: a rescan (the failed frame's bytes
     * after its first sync byte, then the rest of an earlier rescan), then
     * input. Each rescan is a contiguous stretch of the stream ending just
     * before in[in_p]. A rescan holds at most a frame and its checksum. */
    uint8_t rescan[6 + CFG_GPS_UBX_MAX_PAYLOAD + 2];
    uint16_t rs_n, rs_p;
    uint8_t in[CFG_DRV_MAX_BYTES_PER_POLL];
    uint16_t in_n, in_p;
    uint32_t in_t_us; /* when in[] was read */
    uint32_t pos;     /* stream position of in[in_p] */
    char nmea[CFG_GPS_NMEA_MAX + 1];
    uint8_t nmea_n;
    /* NMEA fallback assembly */
    gps_sample nmea_acc;
    bool nmea_have_rmc;
    uint32_t t_last_pvt_us;
    bool pvt_seen;
    /* results */
    bool ever_valid;
    uint32_t t_valid_us;
    bool new_sample;
    drv_health health;
    gps_sample sample;
    gps_counters cnt;
} gps_dev;

void gps_init(gps_dev *d, const gps_cfg *cfg, uint32_t now_us);
/* Configures the receiver (state machine), then parses what is left from
 * earlier polls and, once that is done, at most CFG_DRV_MAX_BYTES_PER_POLL
 * new bytes from the ring, stopping at the first completed solution; true
 * if d->sample is new. */
bool gps_poll(gps_dev *d, uint32_t now_us);
/* Feeds bytes to the parser directly (all of them, through the same
 * parser as gps_poll); returns the number of samples completed (d->sample
 * holds the last). Exposed for fuzzing and tests. */
unsigned gps_feed(gps_dev *d, const uint8_t *b, size_t n, uint32_t now_us);
/* Bytes read from the ring but not parsed yet (waiting for the next poll). */
size_t gps_backlog(const gps_dev *d);
/* Fletcher-8 of the UBX specification over n bytes (class..payload). */
void gps_ubx_checksum(const uint8_t *b, size_t n, uint8_t *ck_a, uint8_t *ck_b);
/* Writes a whole UBX frame (sync, header, payload, checksum) into out
 * (capacity cap); returns its length or 0 if it does not fit. */
size_t gps_ubx_frame(uint8_t cls, uint8_t id, const uint8_t *payload, uint16_t len,
                     uint8_t *out, size_t cap);
/* Sum of the error counters (for STATUS.gps_errors). */
uint32_t gps_errors(const gps_dev *d);

#endif /* GPS_UBLOX_H */
