#include "bench_board_models.h"

#include <string.h>

#include "gps_ublox.h"
#include "host_port.h"

static struct {
    uint8_t regs[128];
    uint32_t n;
    uint64_t next_imu_us;
    uint64_t next_gps_us;
    uint64_t next_sonar_us;
    uint64_t next_rpm_us[2];
    uint32_t itow;
    /* HX711 */
    uint64_t hx_ready_us[2];
    uint8_t hx_pulse[2];
    uint32_t hx_value[2];
} m;

static proto_rx hrx;
static uint8_t hseq;
static uint32_t counts[256];
static proto_status_t last_status;
static bool hrx_ready;

void (*bm_irq_hook)(void);

static int imu_xfer(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)ctx;
    if (bm_irq_hook)
        bm_irq_hook();
    uint8_t reg = tx[0] & 0x7Fu;
    rx[0] = 0;
    if (tx[0] & 0x80u) {
        for (size_t i = 1; i < n; i++)
            rx[i] = m.regs[(reg + i - 1) & 0x7Fu];
    } else {
        for (size_t i = 1; i < n; i++) {
            uint8_t r = (uint8_t)((reg + i - 1) & 0x7Fu);
            if (r == 0x11 && (tx[i] & 1u)) {
                memset(m.regs, 0, sizeof m.regs);
                m.regs[0x75] = 0x47;
            } else {
                m.regs[r] = tx[i];
            }
        }
    }
    return 0;
}

static int hx_index(hal_pin pin)
{
    return (pin == HAL_PIN_HX711_0_SCK || pin == HAL_PIN_HX711_0_DOUT) ? 0 : 1;
}

static void hx_sck(void *ctx, hal_pin pin, bool high, uint64_t t_us)
{
    (void)ctx;
    if (bm_irq_hook)
        bm_irq_hook();
    int i = hx_index(pin);
    if (high) {
        if (m.hx_pulse[i] < 25)
            m.hx_pulse[i]++;
    } else if (m.hx_pulse[i] == 25) {
        m.hx_pulse[i] = 0;
        m.hx_ready_us[i] = t_us + 12500u; /* 80 Hz */
        m.hx_value[i] = (m.hx_value[i] + 977u * (unsigned)(i + 1)) & 0x3FFFFFu;
    }
}

static bool hx_dout(void *ctx, hal_pin pin, uint64_t t_us)
{
    (void)ctx;
    if (bm_irq_hook)
        bm_irq_hook();
    int i = hx_index(pin);
    uint8_t p = m.hx_pulse[i];
    if (p == 0)
        return t_us < m.hx_ready_us[i]; /* low = conversion ready */
    if (p <= 24)
        return (m.hx_value[i] >> (24 - p)) & 1u;
    return true;
}

void bm_attach(void)
{
    memset(&m, 0, sizeof m);
    memset(counts, 0, sizeof counts);
    hrx_ready = false;
    hseq = 0;
    m.regs[0x75] = 0x47;
    hp_spi_attach(imu_xfer, NULL);
    hp_gpio_attach(HAL_PIN_HX711_0_SCK, hx_sck, NULL, NULL);
    hp_gpio_attach(HAL_PIN_HX711_1_SCK, hx_sck, NULL, NULL);
    hp_gpio_attach(HAL_PIN_HX711_0_DOUT, NULL, hx_dout, NULL);
    hp_gpio_attach(HAL_PIN_HX711_1_DOUT, NULL, hx_dout, NULL);
    m.hx_value[0] = 123456;
    m.hx_value[1] = 654321;
    hp_adc_set_mv(HAL_ADC_BATTERY_V, 1100);  /* 12.1 V through the 11:1 divider */
    hp_adc_set_mv(HAL_ADC_BATTERY_I, 1730);  /* 2 A */
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static void gps_fix(uint64_t now)
{
    uint8_t pl[92];
    memset(pl, 0, sizeof pl);
    m.itow += 100;
    put32(pl + 0, m.itow);
    pl[4] = 0xEA; /* 2026 */
    pl[5] = 0x07;
    pl[6] = 12;
    pl[7] = 12;
    pl[8] = 1;
    pl[9] = 2;
    pl[10] = 3;
    pl[11] = 0x07;
    pl[20] = 3;  /* 3D fix */
    pl[21] = 1;  /* gnssFixOK */
    pl[23] = 14; /* satellites */
    put32(pl + 24, (uint32_t)1215468000 + (uint32_t)(now % 1000u));
    put32(pl + 28, 312166000u);
    put32(pl + 32, 12000u);
    put32(pl + 36, 5000u);
    put32(pl + 40, 800u);
    put32(pl + 44, 1200u);
    put32(pl + 68, 150u);
    pl[76] = 120;
    uint8_t f[6 + 92 + 2];
    size_t n = gps_ubx_frame(0x01, 0x07, pl, sizeof pl, f, sizeof f);
    (void)hp_stream_inject(HP_STREAM_GPS, f, n);
}

void bm_advance(uint64_t now)
{
    while (m.next_imu_us <= now) {
        m.n++;
        for (int i = 0; i < 14; i++)
            m.regs[0x1D + i] = (uint8_t)(m.n * 3u + (unsigned)i * 17u + 1u);
        (void)hp_edge_push(HAL_EDGES_IMU_DRDY, (uint32_t)m.next_imu_us, true);
        m.next_imu_us += 1000;
    }
    while (m.next_gps_us <= now) {
        gps_fix(m.next_gps_us);
        m.next_gps_us += 100000;
    }
    while (m.next_sonar_us <= now) {
        static const uint8_t r[] = "R123\r";
        (void)hp_stream_inject(HP_STREAM_SONAR, r, 5);
        m.next_sonar_us += 50000;
    }
    for (int i = 0; i < 2; i++) {
        while (m.next_rpm_us[i] <= now) {
            (void)hp_edge_push(i ? HAL_EDGES_RPM1 : HAL_EDGES_RPM0, (uint32_t)m.next_rpm_us[i], true);
            m.next_rpm_us[i] += i ? 9000u : 10000u; /* 3000 and 3333 rpm at 2 pulses/rev */
        }
    }
}

/* ---- host side ---------------------------------------------------------- */


void bm_send(uint8_t id, const proto_msg_t *msg)
{
    uint8_t p[PROTO_MAX_PAYLOAD], w[PROTO_FRAME_MAX_WIRE];
    size_t n = proto_pack(id, msg, p);
    size_t len = proto_encode_frame(w, sizeof w, hseq++, id, p, n);
    (void)hp_stream_inject(HP_STREAM_HOST, w, len);
}

size_t bm_drain(void)
{
    if (!hrx_ready) {
        proto_rx_init(&hrx);
        hrx_ready = true;
    }
    uint8_t b[4096];
    size_t n, frames = 0;
    while ((n = hp_stream_drain(HP_STREAM_HOST, b, sizeof b)) > 0) {
        const uint8_t *q = b;
        while (n > 0) {
            proto_rx_event ev;
            size_t used = proto_rx_feed(&hrx, q, n, &ev);
            q += used;
            n -= used;
            if (ev.result == PROTO_RX_MESSAGE) {
                counts[ev.id]++;
                frames++;
                if (ev.id == PROTO_ID_STATUS)
                    (void)proto_unpack_status(ev.payload, ev.len, &last_status);
            }
        }
    }
    return frames;
}

uint32_t bm_count(uint8_t id) { return counts[id]; }
const proto_status_t *bm_status(void) { return &last_status; }

bool bm_session_and_arm(void (*pass)(void))
{
    proto_msg_t msg;
    msg.hello_req.proto_version = PROTO_VERSION;
    msg.hello_req.catalogue_hash = PROTO_CATALOGUE_HASH;
    bm_send(PROTO_ID_HELLO_REQ, &msg);
    pass();
    msg.set_outputs.mask = 0xFF;
    for (int i = 0; i < 8; i++)
        msg.set_outputs.pulse_us[i] = i < 2 ? 1000 : 1500;
    bm_send(PROTO_ID_SET_OUTPUTS, &msg);
    pass();
    uint32_t acks = counts[PROTO_ID_ACK];
    msg.arm.magic = PROTO_ARM_MAGIC;
    bm_send(PROTO_ID_ARM, &msg);
    pass();
    return counts[PROTO_ID_ACK] == acks + 1;
}
