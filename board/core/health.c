#include "health.h"

#include "core_cfg.h"

health_sensors health_dev;

static struct {
    uint16_t present;
    uint16_t healthy;
    uint16_t changed;
    uint8_t ch_seen; /* bits 0-1 RPM channels, 4-5 load cells that ever worked */
    uint8_t takeover_channel;
    uint16_t takeover_threshold_us;
    uint8_t passthrough[8];
    bool takeover;
} s;

static const char *const names[8] = {"IMU", "GPS", "RANGE", "RPM", "LOADCELL", "POWER", "RC", "CAN"};

void health_init(uint32_t now_us)
{
    health_sensors *d = &health_dev;
    imu_cfg ic = {.spi = hal_spi_imu(), .drdy = HAL_EDGES_IMU_DRDY, .odr_hz = CFG_IMU_ODR_HZ, .stale_us = 0};
    imu_init(&d->imu, &ic, now_us);
    gps_cfg gc = {.uart = hal_stream_gps(), .generation = GPS_GEN_M9_M10,
                  .initial_baud = 0, .baud = 0, .rate_hz = 0, .timeout_us = 0};
    gps_init(&d->gps, &gc, now_us);
    sonar_cfg sc = sonar_cfg_mb1240(hal_stream_sonar(), HAL_EDGES_SONAR_PW, HAL_PIN_SONAR_TRIG);
    sonar_init(&d->sonar, &sc, now_us);
    for (unsigned i = 0; i < HEALTH_RPMS; i++) {
        rpm_cfg rc = {.edges = i == 0 ? HAL_EDGES_RPM0 : HAL_EDGES_RPM1,
                      .pulses_per_rev = CFG_RPM_PULSES_PER_REV, .timeout_us = 0, .min_period_us = 0};
        rpm_init(&d->rpm[i], &rc, now_us);
    }
    hx711_cfg h0 = {.sck = HAL_PIN_HX711_0_SCK, .dout = HAL_PIN_HX711_0_DOUT, .scale = 0, .ready_timeout_us = 0};
    hx711_cfg h1 = {.sck = HAL_PIN_HX711_1_SCK, .dout = HAL_PIN_HX711_1_DOUT, .scale = 0, .ready_timeout_us = 0};
    hx711_init(&d->hx[0], &h0, now_us);
    hx711_init(&d->hx[1], &h1, now_us);
    power_cfg pc = {.v_ch = HAL_ADC_BATTERY_V, .i_ch = HAL_ADC_BATTERY_I, .v_gain = CFG_POWER_V_GAIN,
                    .v_offset_mv = 0, .i_zero_mv = CFG_POWER_I_ZERO_MV,
                    .i_ma_per_mv = CFG_POWER_I_MA_PER_MV, .present_mv = 0, .period_us = 0};
    power_init(&d->power, &pc, now_us);
    rc_cfg rcc = {.protocol = (rc_protocol)CFG_RC_PROTOCOL, .uart = hal_stream_rc(),
                  .ppm_edges = HAL_EDGES_PPM, .timeout_us = 0};
    rc_init(&d->rc, &rcc, now_us);

    s.present = 0;
    s.healthy = 0;
    s.changed = 0;
    s.ch_seen = 0;
    s.takeover_channel = 0xFF;
    s.takeover_threshold_us = 1800;
    for (uint8_t i = 0; i < 8; i++)
        s.passthrough[i] = i;
    s.takeover = false;
}

static drv_health worst(drv_health a, drv_health b)
{
    if (a == DRV_HEALTH_OK)
        return b;
    return a;
}

drv_health health_verdict(unsigned bit)
{
    const health_sensors *d = &health_dev;
    switch (bit) {
    case 0: return d->imu.health;
    case 1: return d->gps.health;
    case 2: return d->sonar.health;
    case 3: return worst(d->rpm[0].health, d->rpm[1].health);
    case 4: return worst(d->hx[0].health, d->hx[1].health);
    case 5: return d->power.health;
    case 6: return d->rc.health;
    default: return DRV_HEALTH_ABSENT;
    }
}

uint32_t health_poll(uint32_t now_us, bool can_healthy, void (*between)(void))
{
    health_sensors *d = &health_dev;
    uint32_t fresh = 0;
    if (imu_poll(&d->imu, now_us))
        fresh |= HEALTH_IMU;
    if (gps_poll(&d->gps, now_us))
        fresh |= HEALTH_GPS;
    if (sonar_poll(&d->sonar, now_us))
        fresh |= HEALTH_RANGE;
    for (unsigned i = 0; i < HEALTH_RPMS; i++) {
        if (rpm_poll(&d->rpm[i], now_us))
            fresh |= HEALTH_RPM | HEALTH_NEW_RPM(i);
    }
    for (unsigned i = 0; i < HEALTH_LOADCELLS; i++) {
        if (hx711_poll(&d->hx[i], now_us)) {
            fresh |= HEALTH_LOADCELL | HEALTH_NEW_LC(i);
            if (between)
                between();
        }
    }
    if (power_poll(&d->power, now_us))
        fresh |= HEALTH_POWER;
    if (rc_poll(&d->rc, now_us))
        fresh |= HEALTH_RC;

    /* Single sensors: healthy when their driver says OK. Pairs (RPM, load
     * cells): healthy when at least one channel has ever worked and every
     * channel that has is OK now, so a one-rotor stand is healthy. */
    uint16_t h = 0;
    const unsigned singles[5] = {0, 1, 2, 5, 6};
    for (unsigned k = 0; k < 5; k++) {
        if (drv_health_ok(health_verdict(singles[k])))
            h |= (uint16_t)(1u << singles[k]);
    }
    bool rpm_ok = true, lc_ok = true;
    for (unsigned i = 0; i < HEALTH_RPMS; i++) {
        if (drv_health_ok(d->rpm[i].health))
            s.ch_seen |= (uint8_t)(1u << i);
        if ((s.ch_seen >> i) & 1u)
            rpm_ok = rpm_ok && drv_health_ok(d->rpm[i].health);
    }
    for (unsigned i = 0; i < HEALTH_LOADCELLS; i++) {
        if (drv_health_ok(d->hx[i].health))
            s.ch_seen |= (uint8_t)(1u << (4 + i));
        if ((s.ch_seen >> (4 + i)) & 1u)
            lc_ok = lc_ok && drv_health_ok(d->hx[i].health);
    }
    if (rpm_ok && (s.ch_seen & 0x03u))
        h |= HEALTH_RPM;
    if (lc_ok && (s.ch_seen & 0x30u))
        h |= HEALTH_LOADCELL;
    if (d->imu.present)
        s.present |= HEALTH_IMU;
    if (can_healthy)
        h |= HEALTH_CAN;
    s.present |= h;
    s.changed = (uint16_t)(s.healthy ^ h);
    s.healthy = h;
    s.takeover = s.takeover_channel != 0xFF &&
                 rc_takeover_active(&d->rc, s.takeover_channel, s.takeover_threshold_us);
    return fresh;
}

uint16_t health_present(void) { return s.present; }
uint16_t health_healthy(void) { return s.healthy; }
uint16_t health_changed(void) { return s.changed; }

const char *health_sensor_name(unsigned bit) { return bit < 8 ? names[bit] : "?"; }

int health_config_rc(uint8_t protocol, uint8_t takeover_channel, uint16_t threshold_us,
                     const uint8_t passthrough[8], uint8_t *bad_field, uint32_t now_us)
{
    if (protocol > RC_PROTO_PPM) {
        *bad_field = 0;
        return -1;
    }
    if (takeover_channel != 0xFF && takeover_channel >= RC_MAX_CHANNELS) {
        *bad_field = 1;
        return -1;
    }
    if (takeover_channel != 0xFF && (threshold_us < CFG_PWM_MIN_US || threshold_us > CFG_PWM_MAX_US)) {
        *bad_field = 2;
        return -1;
    }
    for (unsigned i = 0; i < 8; i++) {
        if (passthrough[i] != 0xFF && passthrough[i] >= RC_MAX_CHANNELS) {
            *bad_field = 3;
            return -1;
        }
    }
    if (protocol != health_dev.rc.cfg.protocol)
        rc_set_protocol(&health_dev.rc, (rc_protocol)protocol, now_us);
    s.takeover_channel = takeover_channel;
    s.takeover_threshold_us = threshold_us;
    for (unsigned i = 0; i < 8; i++)
        s.passthrough[i] = passthrough[i];
    s.takeover = false;
    return 0;
}

bool health_takeover(void) { return s.takeover; }
const uint8_t *health_passthrough(void) { return s.passthrough; }

uint32_t health_loadcell_errors(void)
{
    return hx711_errors(&health_dev.hx[0]) + hx711_errors(&health_dev.hx[1]);
}
