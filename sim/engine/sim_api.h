/*
 * What the emulator library exports (loaded with ctypes by sim/lib.py).
 * Built with -fvisibility=hidden: only SIM_API symbols are visible, so no
 * firmware name can bind to a libc one (glibc exports `step`).
 */
#ifndef SIM_API_H
#define SIM_API_H

#include <stddef.h>
#include <stdint.h>

#define SIM_API __attribute__((visibility("default")))

/* Fault kinds handled in C (sim_fault). */
enum {
    SIM_F_LINK_DROP = 0,     /* a: dir mask (1 rx = host->board, 2 tx = board->host) */
    SIM_F_CORRUPT = 1,       /* a: rate per byte, b: mode (0 bitflip 1 insert 2 delete 3 burst), c: burst len, d: dir */
    SIM_F_BAUD = 2,          /* a: ratio host/board bit rate */
    SIM_F_LATENCY = 3,       /* a: ms, b: jitter ms */
    SIM_F_IMU_STUCK = 4,
    SIM_F_IMU_ABSENT = 5,
    SIM_F_GPS_LOSS = 6,      /* a: 0 silent, 1 no fix */
    SIM_F_GPS_GLITCH = 7,    /* a: north m, b: east m, c: bad checksum */
    SIM_F_SONAR_NO_ECHO = 8,
    SIM_F_HX711_STUCK = 9,   /* a: channel, b: 0 not ready, 1 frozen */
    SIM_F_ESC_FAILURE = 10,  /* a: rotor */
    SIM_F_LOOP_HANG = 11,
    SIM_F_BROWNOUT = 12,     /* one-shot */
    SIM_F_RC_LOSS = 13,      /* a: 0 silent, 1 failsafe flag */
    SIM_F_COUNT
};

enum { SIM_MODE_FIRMWARE = 0, SIM_MODE_BOOTLOADER = 1, SIM_MODE_HUNG = 2 };

/* Parameters: set after sim_defaults, before sim_start. */
SIM_API int sim_param_count(void);
SIM_API const char *sim_param_name(int i);
SIM_API double sim_param_default(int i);
SIM_API double sim_param_min(int i);
SIM_API double sim_param_max(int i);
SIM_API const char *sim_param_doc(int i);
SIM_API int sim_param_set(const char *name, double v); /* 0, -1 unknown, -2 out of range */
SIM_API double sim_param_get(const char *name);
SIM_API void sim_defaults(void);

/* Power-on of board, models and rig. rig: 0 still, 1 stand, 2 coaxial. */
SIM_API int sim_start(int rig, uint64_t seed);
/* Runs n_us of board time. Returns the mode afterwards. */
SIM_API int sim_run(uint64_t n_us);
SIM_API uint64_t sim_time_us(void);
SIM_API int sim_mode(void);

/* Host link (USART1). Bytes from the host are timed at link.baud from the
 * current board time. */
SIM_API size_t sim_link_rx(const uint8_t *src, size_t n);
SIM_API size_t sim_link_tx(uint8_t *dst, size_t max);
/* Board time at which the last host byte reaches the firmware. */
SIM_API uint64_t sim_link_rx_done_us(void);

/* CAN */
SIM_API int sim_can_rx(uint32_t id, const uint8_t *data, uint8_t len);
SIM_API int sim_can_tx(uint32_t *id, uint8_t *data, uint8_t *len);

SIM_API void sim_fault(int kind, int on, double a, double b, double c, double d);
SIM_API void sim_clear_faults(void);
SIM_API void sim_pilot(const uint16_t *channels_us, int n, int failsafe);
/* An external load on the stand's cells (a calibration mass: N along the
 * thrust axis; a mass on a lever: N m), added to what the rotors produce. */
SIM_API void sim_external_load(double thrust_n, double torque_nm);

/* Resets the board (firmware): cause is hal_reset_cause. */
SIM_API void sim_reset(int cause);
SIM_API int sim_flash_load(const uint8_t *img, size_t n);
SIM_API uint8_t *sim_flash(void);
SIM_API size_t sim_flash_size(void);
SIM_API uint64_t sim_rom_entries(void);

SIM_API const char *sim_truth_names(void);
SIM_API int sim_truth(double *out, int max);
SIM_API const char *sim_stats_names(void);
SIM_API int sim_stats(double *out, int max);

#endif
