/* Driver work per second of full sensor traffic, for callgrind.
 *
 * One second of board time in 100 us passes (a 10 kHz main loop, idle
 * passes included). The outside world: an ICM-42688-P register file on the
 * SPI callback with data-ready at 1 kHz, u-blox NAV-PVT at 10 Hz on the GPS
 * UART at 115200 baud, MB1240 "Rnnn\r" at 20 Hz at 9600 baud, two HX711 at
 * 80 Hz on the GPIO callbacks, two rotors at 3000 rpm with 2 pulses per
 * revolution, S.BUS frames every 14 ms at 100000 baud, the battery ADC, and
 * eight PWM writes at 100 Hz (the SET_OUTPUTS rate). Bytes arrive at their
 * baud rate, not in bursts. Every pass calls every driver's poll inside
 * drv_pass(); bench_drv.py runs this under callgrind with
 * --toggle-collect=drv_pass and subtracts the models' own functions
 * (model_*), which stand for the chips. Prints what the drivers delivered,
 * so the run is known to be full traffic. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <valgrind/callgrind.h>

#include "gps_ublox.h"
#include "host_port.h"
#include "hx711.h"
#include "imu_icm42688.h"
#include "power.h"
#include "pwm.h"
#include "rc_input.h"
#include "rpm.h"
#include "sonar_maxbotix.h"

/* ---- device models (excluded from the figure by name) ------------------- */

static uint8_t g_regs[128];
static uint16_t g_noise = 1;

static int model_spi(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)ctx;
    uint8_t a = tx[0] & 0x7Fu;
    if (tx[0] & 0x80u) {
        for (size_t i = 1; i < n; i++) {
            rx[i] = g_regs[(a + i - 1) & 0x7F];
        }
    } else {
        for (size_t i = 1; i < n; i++) {
            if (((a + i - 1) & 0x7F) != 0x11) {
                g_regs[(a + i - 1) & 0x7F] = tx[i];
            }
        }
    }
    return 0;
}

typedef struct {
    bool ready, sck;
    int pulses;
    uint32_t value;
} model_hx;
static model_hx g_hx[2];

static void model_hx_write(void *ctx, hal_pin pin, bool high, uint64_t t)
{
    model_hx *m = ctx;
    (void)pin;
    (void)t;
    if (high && !m->sck && m->ready) {
        m->pulses++;
    }
    if (!high && m->sck && m->pulses >= 25) {
        m->ready = false;
        m->pulses = 0;
    }
    m->sck = high;
}

static bool model_hx_read(void *ctx, hal_pin pin, uint64_t t)
{
    model_hx *m = ctx;
    (void)pin;
    (void)t;
    if (!m->ready) return true;
    if (m->pulses == 0) return false;
    if (m->pulses <= 24) return ((m->value >> (24 - m->pulses)) & 1u) != 0;
    return true;
}

/* A byte source at a baud rate: `due` bytes of `buf` by board time. */
typedef struct {
    hp_stream_id id;
    uint32_t us_per_byte;
    uint8_t buf[128];
    size_t n, sent;
    uint64_t t0;
} model_uart;

static void model_uart_start(model_uart *u, const uint8_t *b, size_t n, uint64_t now)
{
    memcpy(u->buf, b, n);
    u->n = n;
    u->sent = 0;
    u->t0 = now;
}

static void model_uart_run(model_uart *u, uint64_t now)
{
    if (u->sent >= u->n) return;
    size_t due = (size_t)((now - u->t0) / u->us_per_byte) + 1u;
    if (due > u->n) due = u->n;
    if (due > u->sent) {
        hp_stream_inject(u->id, u->buf + u->sent, due - u->sent);
        u->sent = due;
    }
}

static model_uart g_gps = {HP_STREAM_GPS, 87, {0}, 0, 0, 0};      /* 115200 8N1 */
static model_uart g_sonar = {HP_STREAM_SONAR, 1042, {0}, 0, 0, 0}; /* 9600 8N1 */
static model_uart g_sbus = {HP_STREAM_RC, 120, {0}, 0, 0, 0};      /* 100000 8E2 */

static void model_world(uint64_t now)
{
    uint64_t prev = now - 100;
    /* IMU data-ready every 1 ms */
    if (now / 1000 != prev / 1000) {
        g_noise = (uint16_t)(g_noise * 25173u + 13849u);
        g_regs[0x1F + (g_noise & 7u)] = (uint8_t)g_noise;
        hp_edge_push(HAL_EDGES_IMU_DRDY, (uint32_t)(now - 20), true);
    }
    if (now / 100000 != prev / 100000) {
        uint8_t p[92], f[100];
        memset(p, 0, sizeof p);
        uint32_t itow = (uint32_t)(now / 1000);
        memcpy(p, &itow, 4);
        p[20] = 3;
        gps_ubx_frame(1, 7, p, 92, f, sizeof f);
        model_uart_start(&g_gps, f, 100, now);
    }
    if (now / 50000 != prev / 50000) {
        model_uart_start(&g_sonar, (const uint8_t *)"R123\r", 5, now);
    }
    if (now / 14000 != prev / 14000) {
        uint8_t f[25];
        memset(f, 0x55, sizeof f);
        f[0] = 0x0F;
        f[23] = 0;
        f[24] = 0;
        model_uart_start(&g_sbus, f, 25, now);
    }
    model_uart_run(&g_gps, now);
    model_uart_run(&g_sonar, now);
    model_uart_run(&g_sbus, now);
    /* HX711 conversions at 80 Hz */
    if (now / 12500 != prev / 12500) {
        for (int i = 0; i < 2; i++) {
            g_hx[i].ready = true;
            g_hx[i].pulses = 0;
            g_hx[i].value = (uint32_t)(100000 + (g_noise & 0xFF) + i);
        }
    }
    /* 3000 rpm x 2 pulses per revolution: one pulse every 10 ms per rotor */
    if (now / 10000 != prev / 10000) {
        hp_edge_push(HAL_EDGES_RPM0, (uint32_t)now - 50, true);
        hp_edge_push(HAL_EDGES_RPM1, (uint32_t)now - 70, true);
    }
}

/* ---- the drivers --------------------------------------------------------- */

static imu_dev imu;
static gps_dev gps;
static sonar_dev sonar;
static hx711_dev hx[2];
static rpm_dev rpm[2];
static power_dev pwr;
static rc_dev rc;
static pwm_dev pwm;
static unsigned long n_imu, n_gps, n_sonar, n_hx, n_rpm, n_pwr, n_rc, n_pwm;

__attribute__((noinline)) static void drv_pass(uint32_t now, bool outputs)
{
    n_imu += imu_poll(&imu, now);
    n_gps += gps_poll(&gps, now);
    n_sonar += sonar_poll(&sonar, now);
    n_hx += hx711_poll(&hx[0], now);
    n_hx += hx711_poll(&hx[1], now);
    n_rpm += rpm_poll(&rpm[0], now);
    n_rpm += rpm_poll(&rpm[1], now);
    n_pwr += power_poll(&pwr, now);
    n_rc += rc_poll(&rc, now);
    if (outputs) {
        for (uint8_t c = 0; c < CFG_PWM_CHANNELS; c++) {
            pwm_write(&pwm, c, (uint16_t)(1100u + c * 100u + (now & 63u)));
            n_pwm++;
        }
    }
}

int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 1.0;
    hp_power_on();
    hp_set_delay_policy(HP_DELAY_IGNORED); /* the loop's own clock steps */
    g_regs[0x75] = 0x47;
    hp_spi_attach(model_spi, NULL);
    hp_gpio_attach(HAL_PIN_HX711_0_SCK, model_hx_write, NULL, &g_hx[0]);
    hp_gpio_attach(HAL_PIN_HX711_0_DOUT, NULL, model_hx_read, &g_hx[0]);
    hp_gpio_attach(HAL_PIN_HX711_1_SCK, model_hx_write, NULL, &g_hx[1]);
    hp_gpio_attach(HAL_PIN_HX711_1_DOUT, NULL, model_hx_read, &g_hx[1]);
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1400);
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1800);

    imu_cfg ic = {hal_spi_imu(), HAL_EDGES_IMU_DRDY, 1000, 0};
    imu_init(&imu, &ic, 0);
    gps_cfg gc = {hal_stream_gps(), GPS_GEN_NONE, 0, 115200, 10, 0};
    gps_init(&gps, &gc, 0);
    sonar_cfg sc = sonar_cfg_mb1240(hal_stream_sonar(), HAL_EDGES_SONAR_PW, HAL_PIN_SONAR_TRIG);
    sonar_init(&sonar, &sc, 0);
    hx711_cfg h0 = {HAL_PIN_HX711_0_SCK, HAL_PIN_HX711_0_DOUT, 0.001f, 0};
    hx711_cfg h1 = {HAL_PIN_HX711_1_SCK, HAL_PIN_HX711_1_DOUT, 0.001f, 0};
    hx711_init(&hx[0], &h0, 0);
    hx711_init(&hx[1], &h1, 0);
    rpm_cfg r0 = {HAL_EDGES_RPM0, 2, 0, 0}, r1 = {HAL_EDGES_RPM1, 2, 0, 0};
    rpm_init(&rpm[0], &r0, 0);
    rpm_init(&rpm[1], &r1, 0);
    power_cfg pc = {HAL_ADC_BATTERY_V, HAL_ADC_BATTERY_I, 11.0f, 0.0f, 1650.0f, 25.0f, 0, 10000};
    power_init(&pwr, &pc, 0);
    rc_cfg rcc = {RC_PROTO_SBUS, hal_stream_rc(), HAL_EDGES_PPM, 0};
    rc_init(&rc, &rcc, 0);
    pwm_cfg wc = pwm_cfg_default();
    pwm_init(&pwm, &wc);

    /* 0.2 s of set-up (IMU start-up) outside the measurement */
    uint64_t t = 0;
    for (int i = 0; i < 2000; i++) {
        t += 100;
        hp_time_set(t);
        model_world(t);
        drv_pass((uint32_t)t, false);
    }
    n_imu = n_gps = n_sonar = n_hx = n_rpm = n_pwr = n_rc = n_pwm = 0;
    CALLGRIND_ZERO_STATS;
    long passes = (long)(seconds * 10000.0);
    for (long k = 0; k < passes; k++) {
        t += 100;
        hp_time_set(t);
        model_world(t);
        drv_pass((uint32_t)t, k % 100 == 0);
    }
    printf("passes %ld seconds %.3f imu %lu gps %lu sonar %lu loadcell %lu rpm %lu power %lu "
           "rc %lu pwm %lu\n",
           passes, seconds, n_imu, n_gps, n_sonar, n_hx, n_rpm, n_pwr, n_rc, n_pwm);
    bool full = imu.health == DRV_HEALTH_OK && gps.health == DRV_HEALTH_OK &&
                sonar.health == DRV_HEALTH_OK && hx[0].health == DRV_HEALTH_OK &&
                rc.health == DRV_HEALTH_OK;
    if (!full || n_imu < (unsigned long)(990 * seconds)) {
        fprintf(stderr, "bench_drv: not full traffic (imu %s gps %s sonar %s hx %s rc %s)\n",
                drv_health_name(imu.health), drv_health_name(gps.health),
                drv_health_name(sonar.health), drv_health_name(hx[0].health),
                drv_health_name(rc.health));
        return 1;
    }
    return 0;
}
