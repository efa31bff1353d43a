/* Main-loop work per second of full telemetry (issue 3): IMU 1 kHz,
 * GPS 10 Hz, sonar 20 Hz, load cells 80 Hz, STATUS 10 Hz (plus the other
 * default streams), armed, the host streaming SET_OUTPUTS at 100 Hz.
 *
 * Board time advances 100 us per step; a step runs a pass unless the
 * firmware is still idling in hal_wait_until (the chip sleeps in WFI: no
 * instructions), so what is counted is what the WFI loop executes. bench_board_loop.py runs it under callgrind with
 * --toggle-collect=app_poll after a zeroing at the start of the measured
 * seconds: the instruction count of app_poll, minus what the device models
 * of bench_board_models.c spend inside it (they stand for the outside
 * world), is the figure. This program prints what was sent, so the run is
 * known to be "full telemetry". */
#include <stdio.h>
#include <stdlib.h>

#include <valgrind/callgrind.h>

#include "app.h"
#include "bench_board_models.h"
#include "host_port.h"

/* The firmware idles in hal_wait_until after a pass (WFI on the chip): a
 * step in which it is still waiting (no input arrived, its deadline not
 * reached) runs no pass, as the sleeping M4 executes nothing. */
static long run_passes, slept_steps;
static unsigned long long tx_bytes;

static void pass(void)
{
    (void)hp_time_advance(100);
    bm_advance(hp_time_now());
    if (hp_waiting()) {
        slept_steps++;
    } else {
        (void)hp_run0(app_poll);
        run_passes++;
    }
    tx_bytes += hp_stream_tx_pending(HP_STREAM_HOST);
    (void)bm_drain();
}

int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 2.0;
    hp_power_on();
    bm_attach();
    (void)hp_run0(app_init);
    for (int i = 0; i < 2000; i++)
        pass();
    if (!bm_session_and_arm(pass)) {
        fprintf(stderr, "bench_board_loop: the board refused ARM\n");
        return 1;
    }
    uint32_t c0[256];
    for (int i = 0; i < 256; i++)
        c0[i] = bm_count((uint8_t)i);
    long passes = (long)(seconds * 10000.0);
    /* only the measured seconds count (a no-op outside callgrind) */
    CALLGRIND_ZERO_STATS;
    uint64_t t_start = hp_time_now();
    run_passes = slept_steps = 0;
    tx_bytes = 0;
    proto_msg_t m;
    m.set_outputs.mask = 0xFF;
    for (long k = 0; k < passes; k++) {
        if (k % 100 == 0) {
            for (int i = 0; i < 8; i++)
                m.set_outputs.pulse_us[i] = (uint16_t)(i < 2 ? 1200 + k % 50 : 1500 + k % 30);
            bm_send(PROTO_ID_SET_OUTPUTS, &m);
        }
        pass();
    }
    /* board time also advances by the HX711 bit-banging delays */
    seconds = (double)(hp_time_now() - t_start) / 1e6;
    const proto_status_t *st = bm_status();
    printf("bench_board_loop: board_time_s %.6f\n", seconds);
    printf("bench_board_loop: %.3f s of board time, %ld passes; per second: IMU %.0f, GPS %.0f, "
           "RANGE %.0f, LOADCELL %.0f, STATUS %.0f, OUTPUTS %.0f, RPM %.0f, POWER %.0f\n",
           seconds, passes, (bm_count(PROTO_ID_IMU) - c0[PROTO_ID_IMU]) / seconds,
           (bm_count(PROTO_ID_GPS) - c0[PROTO_ID_GPS]) / seconds,
           (bm_count(PROTO_ID_RANGE) - c0[PROTO_ID_RANGE]) / seconds,
           (bm_count(PROTO_ID_LOADCELL) - c0[PROTO_ID_LOADCELL]) / seconds,
           (bm_count(PROTO_ID_STATUS) - c0[PROTO_ID_STATUS]) / seconds,
           (bm_count(PROTO_ID_OUTPUTS) - c0[PROTO_ID_OUTPUTS]) / seconds,
           (bm_count(PROTO_ID_RPM) - c0[PROTO_ID_RPM]) / seconds,
           (bm_count(PROTO_ID_POWER) - c0[PROTO_ID_POWER]) / seconds);
    printf("bench_board_loop: %ld passes run, %ld steps slept (WFI), %llu waits\n", run_passes,
           slept_steps, (unsigned long long)hp_wait_calls());
    /* each byte sent is one transmit interrupt, which ends a WFI: the wait
     * loop goes round once more (time read, flag test, WFI) */
    printf("bench_board_loop: tx_bytes_per_s %.0f\n", (double)tx_bytes / seconds);
    printf("bench_board_loop: armed %u, sensors healthy 0x%02x, tx_dropped %u, loop_max %u us\n",
           st->arm_state, st->sensors_healthy, st->tx_dropped, st->loop_max_us);
    return st->arm_state == 1 ? 0 : 1;
}
