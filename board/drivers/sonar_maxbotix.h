/*
 * MaxBotix ultrasonic rangefinders: serial "Rnnn\r" output and/or pulse
 * width output.
 *
 * References: MaxBotix XL-MaxSonar-EZ/AE datasheet (MB1200-MB1340; MB1240 =
 * XL-MaxSonar-EZ4): pin 5 serial output, RS232 levels (inverted), 9600 8N1,
 * "R" + three ASCII digits of range in cm + CR; pin 2 pulse width, 58 us per
 * cm; range 20 cm (closer targets read 20) to 765 cm (no target read as
 * 765); pin 4 RX held high or open = range continuously (about 10 Hz).
 * LV-MaxSonar-EZ (MB1000-MB1040): same frame in inches ("Rnnn", 6-254 in),
 * 147 us per inch. The board puts a TTL inverter on the serial line, so the
 * UART sees normal polarity.
 *
 * Status (catalogue range_status): OK; OUT_OF_RANGE for a reading at or
 * below cfg->min_mm (the part clamps close targets to its minimum); NO_ECHO
 * for a reading at or above cfg->no_echo_mm (the part's "no target" value);
 * TIMEOUT if no reading for cfg->timeout_us after one was seen; ABSENT if
 * none was ever seen within cfg->timeout_us of init. Malformed frames ('R'
 * not followed by 3 digits and CR; non-digits; too long) are counted and
 * dropped. Pulse widths come from edges (rising then falling); a pulse
 * longer than no_echo or a falling edge without a rising one is counted.
 */
#ifndef SONAR_MAXBOTIX_H
#define SONAR_MAXBOTIX_H

#include <stdbool.h>
#include <stdint.h>

#include "drv_common.h"
#include "hal.h"

typedef enum {
    SONAR_OK = 0, /* catalogue range_status */
    SONAR_OUT_OF_RANGE = 1,
    SONAR_NO_ECHO = 2,
    SONAR_ABSENT = 3,
    SONAR_TIMEOUT = 4,
} sonar_status;

typedef enum {
    SONAR_MODE_SERIAL = 1, /* bit 0 */
    SONAR_MODE_PW = 2,     /* bit 1 */
    SONAR_MODE_BOTH = 3,   /* both: whichever reading is newest wins */
} sonar_mode;

typedef struct {
    const hal_stream *uart;   /* 9600 8N1 set by init; NULL if not wired */
    hal_edges_id pw_edges;    /* pulse-width edges (both); used if mode has PW */
    sonar_mode mode;
    hal_pin trig;             /* driven high at init to range continuously; HAL_PIN_COUNT = none */
    uint16_t mm_per_unit_x10; /* serial unit: 100 for cm (XL), 254 for inches (LV) */
    uint16_t pw_us_per_unit;  /* 58 per cm (XL), 147 per inch (LV) */
    uint16_t min_mm;          /* reading <= this -> OUT_OF_RANGE (XL: 200) */
    uint16_t no_echo_mm;      /* reading >= this -> NO_ECHO (XL: 7650) */
    uint32_t timeout_us;      /* no reading for this long -> TIMEOUT; 0 means 500000 */
} sonar_cfg;

/* The MB1240 (XL-MaxSonar-EZ4) settings: serial, cm, 20..765 cm. */
sonar_cfg sonar_cfg_mb1240(const hal_stream *uart, hal_edges_id pw_edges, hal_pin trig);

typedef struct {
    uint32_t t_us;        /* poll time of the CR / time of the falling edge */
    uint16_t distance_mm; /* as measured (clamped values kept: status says why) */
    uint8_t quality;      /* % : 100 OK, 0 otherwise */
    uint8_t status;       /* sonar_status */
} sonar_sample;

typedef struct {
    uint32_t readings;    /* frames / pulses decoded */
    uint32_t malformed;   /* bad serial frames */
    uint32_t pw_glitches; /* orphan edges, pulses longer than the no-echo width */
    uint32_t out_of_range;
    uint32_t no_echo;
    uint32_t timeouts;    /* transitions into TIMEOUT */
    uint32_t rx_overruns; /* hal_stream_rx_overruns at the last poll */
} sonar_counters;

typedef struct {
    sonar_cfg cfg;
    char line[8];
    uint8_t line_n;
    bool in_frame;
    bool pw_high;
    uint32_t pw_rise_us;
    bool ever;
    uint32_t t_init_us;
    uint32_t t_last_us;
    drv_health health;
    sonar_sample sample;
    sonar_counters cnt;
} sonar_dev;

void sonar_init(sonar_dev *d, const sonar_cfg *cfg, uint32_t now_us);
bool sonar_poll(sonar_dev *d, uint32_t now_us);
uint32_t sonar_errors(const sonar_dev *d);

#endif /* SONAR_MAXBOTIX_H */
