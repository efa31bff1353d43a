/* MaxBotix driver: the serial frames and pulse widths an MB1240 produces,
 * no-echo, too-close, silence and malformed frames. */
#include <string.h>

#include "host_port.h"
#include "sonar_maxbotix.h"
#include "test_drv_util.h"

static sonar_dev g_d;

static void setup(sonar_mode mode)
{
    hp_power_on();
    sonar_cfg c = sonar_cfg_mb1240(hp_stream(HP_STREAM_SONAR), HAL_EDGES_SONAR_PW, HAL_PIN_SONAR_TRIG);
    c.mode = mode;
    sonar_init(&g_d, &c, hal_time_us());
}

static int feed_poll(const char *s)
{
    hp_stream_inject(HP_STREAM_SONAR, (const uint8_t *)s, strlen(s));
    int n = 0;
    while (hp_stream_rx_pending(HP_STREAM_SONAR) > 0) {
        n += sonar_poll(&g_d, hal_time_us()) ? 1 : 0;
    }
    return n;
}

static void test_serial(void)
{
    setup(SONAR_MODE_SERIAL);
    CHECK_EQ(hp_stream_baud(HP_STREAM_SONAR), 9600);
    CHECK_EQ(hp_stream_parity(HP_STREAM_SONAR), HAL_PARITY_NONE);
    CHECK(hp_gpio_output(HAL_PIN_SONAR_TRIG)); /* pin 4 high: range continuously */
    CHECK_EQ(g_d.sample.status, SONAR_ABSENT);
    hp_time_advance(100000);
    CHECK_EQ(feed_poll("R123\r"), 1);
    CHECK_EQ(g_d.sample.distance_mm, 1230);
    CHECK_EQ(g_d.sample.status, SONAR_OK);
    CHECK_EQ(g_d.sample.quality, 100);
    CHECK_EQ(g_d.sample.t_us, 100000);
    CHECK_EQ(g_d.health, DRV_HEALTH_OK);
    CHECK_EQ(feed_poll("R765\r"), 1); /* MB1240: no target -> 765 cm */
    CHECK_EQ(g_d.sample.status, SONAR_NO_ECHO);
    CHECK_EQ(g_d.sample.quality, 0);
    CHECK_EQ(feed_poll("R020\r"), 1); /* closer than 20 cm reads 20 */
    CHECK_EQ(g_d.sample.status, SONAR_OUT_OF_RANGE);
    CHECK_EQ(g_d.cnt.no_echo, 1);
    CHECK_EQ(g_d.cnt.out_of_range, 1);
    /* two frames in one poll, split frames across polls */
    CHECK_EQ(feed_poll("R100\rR101\r"), 1);
    CHECK_EQ(g_d.sample.distance_mm, 1010);
    CHECK_EQ(feed_poll("R2"), 0);
    CHECK_EQ(feed_poll("50\r"), 1);
    CHECK_EQ(g_d.sample.distance_mm, 2500);
    CHECK_EQ(g_d.cnt.readings, 6);
}

static void test_malformed(void)
{
    setup(SONAR_MODE_SERIAL);
    CHECK_EQ(feed_poll("R12\r"), 0);    /* too short */
    CHECK_EQ(feed_poll("R1a3\r"), 0);   /* not a digit */
    CHECK_EQ(feed_poll("R1234\r"), 0);  /* too long */
    CHECK_EQ(feed_poll("R12R456\r"), 1); /* cut by a new frame: the new one counts */
    CHECK_EQ(g_d.sample.distance_mm, 4560);
    CHECK_EQ(feed_poll("XL-EZ4\r\n"), 0); /* text outside frames is ignored, not counted */
    CHECK_EQ(g_d.cnt.malformed, 4);
    CHECK_EQ(sonar_errors(&g_d), 4);
}

static void test_timeout_and_absent(void)
{
    setup(SONAR_MODE_SERIAL);
    hp_time_advance(400000);
    CHECK(!sonar_poll(&g_d, hal_time_us()));
    hp_time_advance(200000);
    CHECK(sonar_poll(&g_d, hal_time_us())); /* the verdict is news */
    CHECK_EQ(g_d.sample.status, SONAR_ABSENT);
    CHECK_EQ(g_d.health, DRV_HEALTH_ABSENT);
    CHECK_EQ(feed_poll("R300\r"), 1);
    hp_time_advance(600000);
    CHECK(sonar_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.sample.status, SONAR_TIMEOUT);
    CHECK_EQ(g_d.health, DRV_HEALTH_STALE);
    CHECK_EQ(g_d.cnt.timeouts, 1);
    CHECK(!sonar_poll(&g_d, hal_time_us())); /* reported once */
}

static void pulse(uint32_t t, uint32_t width)
{
    hp_edge_push(HAL_EDGES_SONAR_PW, t, true);
    hp_edge_push(HAL_EDGES_SONAR_PW, t + width, false);
}

static void test_pulse_width(void)
{
    setup(SONAR_MODE_PW);
    pulse(1000, 58u * 150u); /* 150 cm */
    hp_time_advance(20000);
    CHECK(sonar_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.sample.distance_mm, 1500);
    CHECK_EQ(g_d.sample.t_us, 1000 + 58 * 150);
    CHECK_EQ(g_d.sample.status, SONAR_OK);
    pulse(30000, 58u * 765u); /* no target: the longest pulse */
    hp_time_advance(50000);
    CHECK(sonar_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.sample.status, SONAR_NO_ECHO);
    /* a falling edge with no rising one, and a pulse far too long */
    hp_edge_push(HAL_EDGES_SONAR_PW, 100000, false);
    pulse(110000, 100000);
    hp_time_advance(150000);
    CHECK(!sonar_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.cnt.pw_glitches, 2);
    /* millimetres from the width, rounded: 5777 us / 58 us per cm = 99.6 cm */
    pulse(300000, 5777);
    hp_time_advance(10000);
    CHECK(sonar_poll(&g_d, hal_time_us()));
    CHECK_EQ(g_d.sample.distance_mm, 996);
}

static void test_bounded(void)
{
    setup(SONAR_MODE_SERIAL);
    char flood[HP_RX_RING_SONAR + 1];
    memset(flood, '7', sizeof flood - 1);
    flood[sizeof flood - 1] = '\0';
    hp_stream_inject(HP_STREAM_SONAR, (const uint8_t *)flood, strlen(flood));
    uint64_t before = hp_stream_rx_taken(HP_STREAM_SONAR);
    sonar_poll(&g_d, hal_time_us());
    CHECK(hp_stream_rx_taken(HP_STREAM_SONAR) - before <= CFG_DRV_MAX_BYTES_PER_POLL);
    CHECK_EQ(hp_stream_rx_pending(HP_STREAM_SONAR), 0);
    CHECK_EQ(feed_poll("R222\r"), 1);
}

int main(void)
{
    RUN(test_serial);
    RUN(test_malformed);
    RUN(test_timeout_and_absent);
    RUN(test_pulse_width);
    RUN(test_bounded);
    return test_summary("test_drv_sonar");
}
