#include "tlm.h"

#include "core_cfg.h"

/* Catalogue rate_hz of 0x10..0x19; IMU_BATCH has none (on at ODR/8 when
 * the ODR is above 1 kHz, so its default is "as fast as batches come"). */
static const uint16_t default_rate[TLM_COUNT] = {
    10,   /* 0x10 STATUS */
    1000, /* 0x11 IMU */
    4000, /* 0x12 IMU_BATCH: 32 kHz ODR / 8 */
    10,   /* 0x13 GPS */
    20,   /* 0x14 RANGE */
    50,   /* 0x15 RPM */
    80,   /* 0x16 LOADCELL */
    10,   /* 0x17 POWER */
    50,   /* 0x18 OUTPUTS */
    50,   /* 0x19 RC_INPUT */
};

#define IMU_IDX (0x11u - TLM_FIRST_ID)
#define BATCH_IDX (0x12u - TLM_FIRST_ID)

static struct {
    uint16_t rate[TLM_COUNT];
    bool started[TLM_COUNT];
    uint64_t next_us[TLM_COUNT];
    bool imu_explicit;
} s;

void tlm_init(void)
{
    for (unsigned i = 0; i < TLM_COUNT; i++) {
        s.rate[i] = default_rate[i];
        s.started[i] = false;
        s.next_us[i] = 0;
    }
    s.imu_explicit = false;
}

static uint16_t max_rate(unsigned idx)
{
    return idx == BATCH_IDX ? default_rate[BATCH_IDX] : CFG_TLM_RATE_MAX_HZ;
}

int tlm_set_rate(uint8_t msg_id, uint16_t rate_hz, uint8_t *bad_field)
{
    if (msg_id < TLM_FIRST_ID || msg_id > TLM_LAST_ID) {
        *bad_field = 0;
        return -1;
    }
    unsigned i = msg_id - TLM_FIRST_ID;
    if (rate_hz > max_rate(i)) {
        *bad_field = 1;
        return -1;
    }
    s.rate[i] = rate_hz;
    s.started[i] = false;
    if (i == IMU_IDX)
        s.imu_explicit = true;
    return 0;
}

uint16_t tlm_rate(uint8_t msg_id)
{
    if (msg_id < TLM_FIRST_ID || msg_id > TLM_LAST_ID)
        return 0;
    return s.rate[msg_id - TLM_FIRST_ID];
}

void tlm_set_imu_odr(uint16_t odr_hz)
{
    if (s.imu_explicit)
        return;
    s.rate[IMU_IDX] = odr_hz > CFG_TLM_RATE_MAX_HZ ? CFG_TLM_RATE_MAX_HZ : odr_hz;
    s.started[IMU_IDX] = false;
}

static bool schedule(unsigned i, uint64_t t, uint64_t slack_div)
{
    if (s.rate[i] == 0)
        return false;
    uint64_t period = 1000000u / s.rate[i];
    uint64_t slack = slack_div ? period / slack_div : 0;
    if (!s.started[i]) {
        s.started[i] = true;
        s.next_us[i] = t + period;
        return true;
    }
    if (t + slack < s.next_us[i])
        return false;
    s.next_us[i] += period;
    /* Fallen more than a period behind (stream paused, loop stalled): restart
     * the phase instead of sending a burst to catch up. */
    if (s.next_us[i] + period <= t + slack)
        s.next_us[i] = t + period;
    return true;
}

bool tlm_due(uint8_t msg_id, uint64_t now_us)
{
    if (msg_id < TLM_FIRST_ID || msg_id > TLM_LAST_ID)
        return false;
    return schedule(msg_id - TLM_FIRST_ID, now_us, 0);
}

bool tlm_take(uint8_t msg_id, uint64_t t_us)
{
    if (msg_id < TLM_FIRST_ID || msg_id > TLM_LAST_ID)
        return false;
    return schedule(msg_id - TLM_FIRST_ID, t_us, 16);
}

uint64_t tlm_next_due_us(void)
{
    static const uint8_t periodic[] = {0x10u, 0x15u, 0x17u, 0x18u, 0x19u};
    uint64_t t = UINT64_MAX;
    for (unsigned k = 0; k < sizeof periodic; k++) {
        unsigned i = periodic[k] - TLM_FIRST_ID;
        if (s.rate[i] == 0)
            continue;
        uint64_t n = s.started[i] ? s.next_us[i] : 0u;
        if (n < t)
            t = n;
    }
    return t;
}
