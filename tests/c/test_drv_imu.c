/* ICM-42688-P driver against a register-level fake of the chip on the
 * host port's SPI bus, with data-ready edges from the host port. */
#include <string.h>

#include "host_port.h"
#include "imu_icm42688.h"
#include "test_drv_util.h"

typedef struct {
    uint8_t reg[128];
    uint8_t who;
    bool dead;       /* MISO floats high: every byte reads 0xFF */
    bool bus_fail;   /* the SPI peripheral reports an error */
    int soft_resets;
    int writes;
    int bursts;      /* reads starting at TEMP_DATA1 */
    size_t last_burst_len;
} fake_icm;

static void fake_reset_regs(fake_icm *f)
{
    memset(f->reg, 0, sizeof f->reg);
    f->reg[0x75] = f->who;
    f->reg[0x64] = 0x10; /* INT_CONFIG1 reset value: INT_ASYNC_RESET set */
    f->reg[0x4F] = 0x06; /* GYRO_CONFIG0 reset: 2000 dps, 1 kHz */
    f->reg[0x50] = 0x06;
}

static int fake_xfer(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    fake_icm *f = ctx;
    if (f->bus_fail) {
        return -1;
    }
    if (f->dead) {
        memset(rx, 0xFF, n);
        return 0;
    }
    uint8_t addr = tx[0] & 0x7Fu;
    rx[0] = 0;
    if (tx[0] & 0x80u) {
        if (addr == 0x1D) {
            f->bursts++;
            f->last_burst_len = n - 1;
        }
        for (size_t i = 1; i < n; i++) {
            rx[i] = f->reg[(addr + i - 1) & 0x7F];
        }
        return 0;
    }
    for (size_t i = 1; i < n; i++) {
        uint8_t a = (uint8_t)((addr + i - 1) & 0x7F);
        f->writes++;
        if (a == 0x11 && (tx[i] & 1u)) {
            f->soft_resets++;
            fake_reset_regs(f);
            continue;
        }
        if (a == 0x75) {
            continue; /* read-only */
        }
        f->reg[a] = tx[i];
        rx[i] = 0;
    }
    return 0;
}

static void put_be(fake_icm *f, uint8_t reg, int16_t v)
{
    f->reg[reg] = (uint8_t)((uint16_t)v >> 8);
    f->reg[reg + 1] = (uint8_t)((uint16_t)v & 0xFF);
}

static void set_sample(fake_icm *f, int16_t ax, int16_t ay, int16_t az, int16_t gx, int16_t gy,
                       int16_t gz, int16_t t)
{
    put_be(f, 0x1D, t);
    put_be(f, 0x1F, ax);
    put_be(f, 0x21, ay);
    put_be(f, 0x23, az);
    put_be(f, 0x25, gx);
    put_be(f, 0x27, gy);
    put_be(f, 0x29, gz);
}

static fake_icm g_f;
static imu_dev g_d;

static void step(uint32_t dt)
{
    hp_time_advance(dt);
    (void)imu_poll(&g_d, hal_time_us());
}

/* Power on, attach the fake, run the driver through its set-up. */
static void bring_up(uint8_t who)
{
    hp_power_on();
    memset(&g_f, 0, sizeof g_f);
    g_f.who = who;
    fake_reset_regs(&g_f);
    hp_spi_attach(fake_xfer, &g_f);
    imu_cfg cfg = {hal_spi_imu(), HAL_EDGES_IMU_DRDY, 0, 0};
    imu_init(&g_d, &cfg, hal_time_us());
    for (int i = 0; i < 60; i++) {
        step(1000);
    }
}

static void test_configures_chip(void)
{
    bring_up(0x47);
    CHECK_EQ(g_d.state, IMU_ST_RUN);
    CHECK(g_d.present);
    CHECK_EQ(g_f.soft_resets, 1);
    CHECK_EQ(g_f.reg[0x4E], 0x0F); /* PWR_MGMT0: gyro + accel low noise */
    CHECK_EQ(g_f.reg[0x4F], 0x06); /* GYRO_CONFIG0: +-2000 dps, 1 kHz */
    CHECK_EQ(g_f.reg[0x50], 0x06); /* ACCEL_CONFIG0: +-16 g, 1 kHz */
    CHECK_EQ(g_f.reg[0x14], 0x03); /* INT_CONFIG: INT1 pulsed push-pull active high */
    CHECK_EQ(g_f.reg[0x64], 0x00); /* INT_CONFIG1: async reset cleared */
    CHECK_EQ(g_f.reg[0x65], 0x08); /* INT_SOURCE0: UI_DRDY_INT1_EN */
    CHECK_EQ(g_d.health, DRV_HEALTH_INIT); /* configured, no sample yet */
}

static void test_samples_at_edge_time(void)
{
    bring_up(0x47);
    /* 1 g on z: 2048 counts at +-16 g; 100 dps on x: 1640 counts; 30 degC */
    set_sample(&g_f, 10, -20, 2048, 1640, -164, 0, (int16_t)(5.0 * 132.48));
    uint32_t t_edge = hal_time_us() + 300;
    hp_edge_push(HAL_EDGES_IMU_DRDY, t_edge, true);
    hp_time_advance(500);
    CHECK(imu_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.sample.t_us, t_edge);
    CHECK_EQ(g_d.sample.accel[0], 10);
    CHECK_EQ(g_d.sample.accel[1], -20);
    CHECK_EQ(g_d.sample.accel[2], 2048);
    CHECK_EQ(g_d.sample.gyro[0], 1640);
    CHECK_EQ(g_d.sample.gyro[1], -164);
    CHECK_NEAR(g_d.sample.accel[2] / IMU_ACCEL_LSB_PER_G, 1.0, 1e-6);
    CHECK_NEAR(g_d.sample.gyro[0] / IMU_GYRO_LSB_PER_DPS, 100.0, 1e-4);
    CHECK_NEAR(g_d.sample.temp / IMU_TEMP_LSB_PER_DEGC + IMU_TEMP_OFFSET_DEGC, 30.0, 0.01);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    CHECK_EQ(g_f.last_burst_len, 17); /* TEMP_DATA1 .. INT_STATUS in one burst */
    CHECK(!imu_poll(&g_d, hal_time_us())); /* no new edge, no new sample */

    /* three edges before the next poll: one read, two counted as missed */
    set_sample(&g_f, 11, -20, 2049, 1641, -164, 1, 660);
    uint32_t t0 = hal_time_us();
    hp_edge_push(HAL_EDGES_IMU_DRDY, t0 + 100, true);
    hp_edge_push(HAL_EDGES_IMU_DRDY, t0 + 1100, true);
    hp_edge_push(HAL_EDGES_IMU_DRDY, t0 + 2100, true);
    int bursts = g_f.bursts;
    hp_time_advance(2500);
    CHECK(imu_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_f.bursts, bursts + 1);
    CHECK_EQ(g_d.sample.t_us, t0 + 2100);
    CHECK_EQ(g_d.cnt.missed, 2);
    CHECK_EQ(g_d.cnt.samples, 2);
}

static void test_wrong_id_and_absent(void)
{
    bring_up(0x12); /* some other InvenSense part */
    CHECK_EQ(g_d.health, DRV_HEALTH_WRONG_ID);
    CHECK_EQ(g_d.who_am_i, 0x12);
    CHECK(!g_d.present);
    CHECK_EQ(g_f.soft_resets, 0); /* never configures a chip it does not know */
    CHECK(g_d.cnt.probes >= 1);

    hp_power_on();
    memset(&g_d, 0, sizeof g_d);
    imu_cfg cfg = {hal_spi_imu(), HAL_EDGES_IMU_DRDY, 1000, 0};
    imu_init(&g_d, &cfg, 0); /* no device attached: the bus reads 0xFF */
    for (int i = 0; i < 250; i++) {
        step(1000);
    }
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);
    CHECK_EQ(g_d.who_am_i, 0xFF);
    /* retried every 100 ms: 250 ms -> the first probe and two retries */
    CHECK_EQ(g_d.cnt.probes, 3);

    bring_up(0x00); /* MISO held low */
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);

    /* a chip that appears later (hot-plugged bench IMU) is found by a retry */
    g_f.who = 0x47;
    fake_reset_regs(&g_f);
    for (int i = 0; i < 200; i++) {
        step(1000);
    }
    CHECK_EQ(g_d.state, IMU_ST_RUN);
    CHECK(g_d.present);
}

static void test_stops_answering_then_stale(void)
{
    bring_up(0x47);
    set_sample(&g_f, 1, 2, 2048, 3, 4, 5, 100);
    hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
    step(100);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    g_f.dead = true;
    for (int i = 0; i < 30; i++) {
        hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
        step(1000);
    }
    CHECK_EQ(g_d.cnt.no_answer, 30);
    CHECK_EQ(g_d.health, DRV_HEALTH_STALE); /* 20 ms default */
    CHECK_EQ(g_d.cnt.stale, 1);
    g_f.dead = false;
    set_sample(&g_f, 1, 2, 2047, 3, 4, 5, 100);
    hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
    step(100);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);

    /* no data-ready edges at all (INT line broken): stale too */
    for (int i = 0; i < 25; i++) {
        step(1000);
    }
    CHECK_EQ(g_d.health, DRV_HEALTH_STALE);
    CHECK_EQ(g_d.cnt.stale, 2);
}

static void test_stuck_and_bus_error(void)
{
    bring_up(0x47);
    set_sample(&g_f, 5, 5, 2000, 7, 7, 7, 99);
    for (unsigned i = 0; i < CFG_IMU_STUCK_SAMPLES + 2; i++) {
        hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
        step(1000);
    }
    CHECK_EQ(g_d.health, DRV_HEALTH_STUCK);
    CHECK_EQ(g_d.cnt.stuck, 1);
    set_sample(&g_f, 6, 5, 2000, 7, 7, 7, 99);
    hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
    step(1000);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);

    g_f.bus_fail = true;
    hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
    step(1000);
    CHECK_EQ(g_d.cnt.bus_errors, 1);
    CHECK(imu_errors(&g_d) >= 2);

    /* bus failing from the start */
    hp_power_on();
    hp_spi_attach(fake_xfer, &g_f);
    imu_cfg cfg = {hal_spi_imu(), HAL_EDGES_IMU_DRDY, 1000, 0};
    imu_init(&g_d, &cfg, 0);
    step(1000);
    CHECK_EQ(g_d.health, DRV_HEALTH_BUS_ERROR);
}

/* A chip that answers WHO_AM_I but does not keep its configuration (a
 * clone, or a bus that corrupts writes): the read-back check refuses it. */
static int forgetful_xfer(void *ctx, const uint8_t *tx, uint8_t *rx, size_t n)
{
    fake_icm *f = ctx;
    int r = fake_xfer(ctx, tx, rx, n);
    f->reg[0x4F] = 0x66;
    return r;
}

static void test_config_readback(void)
{
    hp_power_on();
    memset(&g_f, 0, sizeof g_f);
    g_f.who = 0x47;
    fake_reset_regs(&g_f);
    hp_spi_attach(forgetful_xfer, &g_f);
    imu_cfg cfg = {hal_spi_imu(), HAL_EDGES_IMU_DRDY, 0, 0};
    imu_init(&g_d, &cfg, 0);
    for (int i = 0; i < 5; i++) {
        step(1000);
    }
    CHECK_EQ(g_d.health, DRV_HEALTH_BUS_ERROR);
    CHECK(g_d.state != IMU_ST_RUN);
    CHECK(g_d.cnt.no_answer >= 1);
}

static void test_odr(void)
{
    CHECK(imu_odr_supported(1000));
    CHECK(imu_odr_supported(4000));
    CHECK(!imu_odr_supported(8000)); /* needs FIFO reads: refused, not silently empty */
    CHECK(imu_odr_supported(500));
    CHECK(!imu_odr_supported(1234));
    CHECK(!imu_odr_supported(0));
    bring_up(0x47);
    CHECK_EQ(imu_set_odr(&g_d, 333, hal_time_us()), HAL_ERR_ARG);
    CHECK_EQ(imu_set_odr(&g_d, 4000, hal_time_us()), HAL_OK);
    for (int i = 0; i < 60; i++) {
        step(1000);
    }
    CHECK_EQ(g_d.state, IMU_ST_RUN);
    CHECK_EQ(g_f.reg[0x4F], 0x04); /* 4 kHz code */
    CHECK_EQ(g_f.reg[0x50], 0x04);
    CHECK_EQ(g_f.reg[0x64], 0x60); /* short pulses above 4 kHz */
}

static void test_no_bus(void)
{
    hp_power_on();
    imu_cfg cfg = {NULL, HAL_EDGES_IMU_DRDY, 0, 0};
    imu_init(&g_d, &cfg, 0);
    CHECK(!imu_poll(&g_d, 1000));
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);
    CHECK_EQ(hp_spi_transfers(), 0);
}

static void test_bounded_work(void)
{
    bring_up(0x47);
    set_sample(&g_f, 1, 1, 1, 1, 1, 1, 1);
    for (int i = 0; i < (int)HP_EDGE_QUEUE; i++) {
        hp_edge_push(HAL_EDGES_IMU_DRDY, hal_time_us(), true);
    }
    uint32_t spi0 = hp_spi_transfers();
    (void)imu_poll(&g_d, hal_time_us());
    CHECK_EQ(hp_spi_transfers() - spi0, 1); /* one burst, however many edges */
    CHECK_EQ(hp_edges_pending(HAL_EDGES_IMU_DRDY), HP_EDGE_QUEUE - CFG_DRV_MAX_EDGES_PER_POLL);
}

int main(void)
{
    RUN(test_configures_chip);
    RUN(test_samples_at_edge_time);
    RUN(test_wrong_id_and_absent);
    RUN(test_stops_answering_then_stale);
    RUN(test_stuck_and_bus_error);
    RUN(test_odr);
    RUN(test_config_readback);
    RUN(test_bounded_work);
    RUN(test_no_bus);
    return test_summary("test_drv_imu");
}
