/*
 * The emulator's C side: shared state of the engine (engine.c) and the
 * physics rigs (physics.c). The exported API is sim_api.h.
 */
#ifndef SIM_SIM_H
#define SIM_SIM_H

#include <stdbool.h>
#include <stdint.h>

#include "params.h"
#include "rng.h"

typedef enum { SIM_RIG_STILL = 0, SIM_RIG_STAND = 1, SIM_RIG_COAXIAL = 2 } sim_rig;

typedef struct {
#define SIM_PARAM_FIELD(name, field, def, lo, hi, doc) double field;
    SIM_PARAMS(SIM_PARAM_FIELD)
#undef SIM_PARAM_FIELD
} sim_params;

typedef struct {
    bool present;
    bool failed;      /* ESC/motor failure fault */
    double omega;     /* rad/s */
    double throttle;  /* 0..1 from the ESC pulse */
    double pitch;     /* -1..1 from the pitch servo */
    double thrust, torque; /* N, N m (torque as reaction on the frame, signed by spin) */
    double angle;     /* rad, for the tachometer */
    double power_w;   /* shaft power */
} sim_rotor;

typedef struct {
    double t;                 /* s of board time at the last physics step */
    sim_rotor rotor[2];
    double pos[3], vel[3];    /* NED, m, m/s */
    double q[4];              /* body to NED, w x y z */
    double w[3];              /* body rates, rad/s */
    double f_body[3];         /* specific force in body axes, m/s^2 */
    bool on_ground;
    double load[2];           /* true thrust (N) and torque (N m) on the load cells */
    double v_batt, i_batt, consumed_mah;
    double pulse_us[8];       /* PWM the timers drive (0 = no pulses) */
    double delta_lat, delta_lon; /* cyclic angles, rad */
    double ext_load[2];       /* a calibration mass / lever on the cells: N, N m */
} sim_world;

extern sim_params g_par;
extern sim_world g_world;
extern sim_rig g_rig;

void physics_reset(sim_world *w, const sim_params *p, sim_rig rig);
/* One step of dt seconds, the PWM pulses already in w->pulse_us. */
void physics_step(sim_world *w, const sim_params *p, sim_rig rig, double dt);
/* Euler angles (roll, pitch, yaw) of w->q. */
void physics_euler(const sim_world *w, double e[3]);
/* Height above ground along the body's down axis for the sonar, m; < 0: no target. */
double physics_sonar_range(const sim_world *w, const sim_params *p, sim_rig rig);

#endif
