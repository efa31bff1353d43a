/* Latency from the last byte of a SET_OUTPUTS frame to the new compare
 * value, in board time, on the host build with full telemetry running
 * (issue 3: goal <= 50 us; PX4IO measured 285 us average).
 *
 * Board time on the host port advances only when its caller says so. Here
 * the caller ties it to the host's monotonic clock: before every pass the
 * board clock is set to the elapsed host time, so board time is the time
 * the firmware actually spends executing on this machine. The frame's last
 * byte lands at a uniformly random moment of the previous pass (the UART
 * ISR would put it in the ring then); it waits for the next pass, which
 * decodes it and writes the timer. The latency is measured from that
 * landing moment to the hal_pwm_write of the new value (a PWM write
 * listener reads the host clock), so it includes the wait for the pass,
 * the link drain, COBS/CRC, dispatch, clamping and the PWM driver. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "app.h"
#include "bench_board_models.h"
#include "host_port.h"

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static uint64_t w0_ns, board0_us;
static uint16_t want;
static uint64_t hit_ns;

static void on_pwm(void *ctx, uint8_t ch, uint16_t pulse, uint64_t t_us)
{
    (void)ctx;
    (void)t_us;
    if (ch == 0 && want && pulse == want && !hit_ns)
        hit_ns = mono_ns();
}

/* One pass with board time = host time; returns its start and end. */
static void pass_timed(uint64_t *s, uint64_t *e)
{
    uint64_t now = mono_ns();
    uint64_t b = board0_us + (now - w0_ns) / 1000u;
    if (b > hp_time_now())
        hp_time_set(b);
    bm_advance(hp_time_now());
    *s = mono_ns();
    (void)hp_run0(app_poll);
    *e = mono_ns();
    (void)bm_drain();
}

static void pass_stepped(void)
{
    (void)hp_time_advance(100);
    bm_advance(hp_time_now());
    (void)hp_run0(app_poll);
    (void)bm_drain();
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

int main(int argc, char **argv)
{
    int trials = argc > 1 ? atoi(argv[1]) : 2000;
    hp_power_on();
    bm_attach();
    (void)hp_run0(app_init);
    for (int i = 0; i < 2000; i++) /* 200 ms: the IMU starts, everything streams */
        pass_stepped();
    if (!bm_session_and_arm(pass_stepped)) {
        fprintf(stderr, "bench_board_latency: the board refused ARM\n");
        return 1;
    }
    hp_pwm_attach(on_pwm, NULL);
    board0_us = hp_time_now();
    w0_ns = mono_ns();
    srand(11);
    double *lat = malloc(sizeof(double) * (size_t)trials);
    if (!lat)
        return 1;
    uint64_t s, e, passes = 0, pass_ns = 0;
    int got = 0;
    for (int k = 0; k < trials; k++) {
        /* the loop runs on for 0..1 ms of board time between frames, so
         * frames land in idle passes and in busy ones (IMU reads,
         * telemetry) in proportion to the time each takes */
        uint64_t until = hp_time_now() + (uint64_t)(rand() % 1000);
        while (hp_time_now() < until) {
            pass_timed(&s, &e);
            passes++;
            pass_ns += e - s;
        }
        pass_timed(&s, &e);
        passes++;
        pass_ns += e - s;
        uint64_t land = s + (uint64_t)((double)(e - s) * ((double)rand() / ((double)RAND_MAX + 1.0)));
        want = (uint16_t)(1100 + (k % 2) * 100 + (k % 7));
        hit_ns = 0;
        proto_msg_t m;
        m.set_outputs.mask = 0xFF;
        for (int i = 0; i < 8; i++)
            m.set_outputs.pulse_us[i] = i < 2 ? want : 1500;
        bm_send(PROTO_ID_SET_OUTPUTS, &m);
        pass_timed(&s, &e);
        passes++;
        pass_ns += e - s;
        if (hit_ns) {
            lat[got++] = (double)(hit_ns - land) / 1000.0;
        }
        want = 0;
    }
    qsort(lat, (size_t)got, sizeof lat[0], cmp);
    double sum = 0;
    for (int i = 0; i < got; i++)
        sum += lat[i];
    double mean = got ? sum / got : 0;
    const proto_status_t *st = bm_status();
    printf("bench_board_latency: SET_OUTPUTS last byte -> compare value, board time = host time\n");
    printf("  %.2f s of board time, %llu passes, trials %d, applied %d, mean pass %.2f us, telemetry imu %u gps %u range %u loadcell %u status %u\n",
           (double)(hp_time_now() - board0_us) / 1e6, (unsigned long long)passes, trials, got, (double)pass_ns / (double)passes / 1000.0, bm_count(PROTO_ID_IMU),
           bm_count(PROTO_ID_GPS), bm_count(PROTO_ID_RANGE), bm_count(PROTO_ID_LOADCELL),
           bm_count(PROTO_ID_STATUS));
    printf("  latency mean %.2f us, median %.2f us, p99 %.2f us, max %.2f us\n", mean,
           got ? lat[got / 2] : 0, got ? lat[(int)(got * 0.99)] : 0, got ? lat[got - 1] : 0);
    printf("  ratio to the goal (50 us): mean %.3f, p99 %.3f; PX4IO average 285 us / ours: %.0fx\n",
           mean / 50.0, (got ? lat[(int)(got * 0.99)] : 0) / 50.0, mean > 0 ? 285.0 / mean : 0);
    printf("  armed %u, failsafe %u, tx_dropped %u\n", st->arm_state, st->failsafe, st->tx_dropped);
    free(lat);
    return got == trials ? 0 : 1;
}
