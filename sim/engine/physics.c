/*
 * The physics rigs: still board, thrust stand (one or two rotors), and the
 * coaxial helicopter of "Modeling and Simulation of a New Coaxial
 * Helicopter" (6-DOF Newton-Euler, NED world / FRD body frames, diagonal
 * inertia). Scalar C, semi-implicit Euler at the engine's physics step.
 */
#include <math.h>
#include <string.h>

#include "sim.h"
#include "simmath.h"

static void quat_rotate(const double q[4], const double v[3], double out[3])
{
    /* out = q v q* (body -> NED) */
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double r00 = 1 - 2 * (y * y + z * z), r01 = 2 * (x * y - w * z), r02 = 2 * (x * z + w * y);
    double r10 = 2 * (x * y + w * z), r11 = 1 - 2 * (x * x + z * z), r12 = 2 * (y * z - w * x);
    double r20 = 2 * (x * z - w * y), r21 = 2 * (y * z + w * x), r22 = 1 - 2 * (x * x + y * y);
    out[0] = r00 * v[0] + r01 * v[1] + r02 * v[2];
    out[1] = r10 * v[0] + r11 * v[1] + r12 * v[2];
    out[2] = r20 * v[0] + r21 * v[1] + r22 * v[2];
}

static void quat_rotate_inv(const double q[4], const double v[3], double out[3])
{
    double qc[4] = {q[0], -q[1], -q[2], -q[3]};
    quat_rotate(qc, v, out);
}

void physics_euler(const sim_world *w, double e[3])
{
    double qw = w->q[0], x = w->q[1], y = w->q[2], z = w->q[3];
    e[0] = atan2(2 * (qw * x + y * z), 1 - 2 * (x * x + y * y));
    double s = 2 * (qw * y - z * x);
    e[1] = fabs(s) >= 1 ? copysign(SIM_PI / 2, s) : asin(s);
    e[2] = atan2(2 * (qw * z + x * y), 1 - 2 * (y * y + z * z));
}

void physics_reset(sim_world *w, const sim_params *p, sim_rig rig)
{
    memset(w, 0, sizeof *w);
    w->q[0] = 1.0;
    w->on_ground = true;
    w->rotor[0].present = rig != SIM_RIG_STILL && p->up_present > 0.5;
    w->rotor[1].present = rig != SIM_RIG_STILL && p->lo_present > 0.5;
    w->v_batt = p->bat_vfull;
    w->f_body[2] = -SIM_G;
}

static double servo_pos(double pulse)
{
    if (pulse < 500.0) {
        return 0.0; /* no pulses: a servo holds where it is; we take neutral */
    }
    return sim_clamp((pulse - 1500.0) / 500.0, -1.0, 1.0);
}

static void rotors_step(sim_world *w, const sim_params *p, double dt, bool pitch_servos)
{
    const double kT[2] = {p->up_kT, p->lo_kT}, kQ[2] = {p->up_kQ, p->lo_kQ};
    const double kTp[2] = {p->up_kTp, p->lo_kTp}, kQp[2] = {p->up_kQp, p->lo_kQp};
    const double tau[2] = {p->up_tau, p->lo_tau}, wmax[2] = {p->up_wmax, p->lo_wmax};
    const double spin[2] = {p->up_spin, p->lo_spin};
    double vbat_ratio = w->v_batt / p->bat_vfull;
    double p_shaft = 0.0;
    for (int i = 0; i < 2; i++) {
        sim_rotor *r = &w->rotor[i];
        if (!r->present) {
            continue;
        }
        double pulse = w->pulse_us[i];
        /* An ESC without pulses (or below 1000 us) stops the motor. */
        r->throttle = pulse < 900.0 ? 0.0 : sim_clamp((pulse - 1000.0) / 1000.0, 0.0, 1.0);
        r->pitch = pitch_servos ? servo_pos(w->pulse_us[2 + i]) : 0.0;
        double target = r->failed ? 0.0 : r->throttle * wmax[i] * vbat_ratio;
        double a = dt / (tau[i] + dt);
        r->omega += a * (target - r->omega);
        if (r->omega < 0) {
            r->omega = 0;
        }
        double o2 = r->omega * r->omega;
        double tscale = 1.0 + kTp[i] * r->pitch, qscale = 1.0 + kQp[i] * r->pitch;
        r->thrust = kT[i] * (tscale > 0 ? tscale : 0) * o2;
        double q = kQ[i] * (qscale > 0.05 ? qscale : 0.05) * o2;
        r->torque = spin[i] * q;
        r->power_w = q * r->omega;
        r->angle = fmod(r->angle + r->omega * dt, 2.0 * SIM_PI * 1024.0);
        p_shaft += r->power_w;
    }
    /* battery: open-circuit voltage falls linearly with the charge used */
    double soc = 1.0 - w->consumed_mah / p->bat_cap;
    if (soc < 0) {
        soc = 0;
    }
    double voc = p->bat_vempty + (p->bat_vfull - p->bat_vempty) * soc;
    double i = p->bat_iidle + p_shaft / (p->bat_eff * (w->v_batt > 1.0 ? w->v_batt : 1.0));
    w->i_batt = i;
    w->v_batt = voc - i * p->bat_r;
    w->consumed_mah += i * dt / 3.6;
}

static void coaxial_step(sim_world *w, const sim_params *p, double dt)
{
    /* servos: channel 2 delta_lat, channel 3 delta_lon */
    w->delta_lat = servo_pos(w->pulse_us[2]) * p->cx_servo;
    w->delta_lon = servo_pos(w->pulse_us[3]) * p->cx_servo;
    w->rotor[0].pitch = w->rotor[1].pitch = 0.0;
    double T = w->rotor[0].thrust + w->rotor[1].thrust;
    double sl = sin(w->delta_lat), cl = cos(w->delta_lat);
    double sn = sin(w->delta_lon), cn = cos(w->delta_lon);
    /* F = [-2 beta sin dlat cos dlon, -2 beta sin dlon, 2 beta cos dlat cos dlon] Omega^2 with
     * beta < 0 (the paper), i.e. T along (sin dlat cos dlon, sin dlon, -cos dlat cos dlon). */
    double F[3] = {T * sl * cn, T * sn, -T * cl * cn};
    /* L = -2 d beta sin dlon Omega^2, M = 2 d beta sin dlat cos dlon Omega^2: r x F, r = (0,0,-d) */
    double M[3] = {p->cx_d * F[1], -p->cx_d * F[0], w->rotor[0].torque + w->rotor[1].torque};
    /* (N = gamma1 Omega1^2 + gamma2 Omega2^2, with gamma = spin k_Q) */
    double m = p->cx_mass;
    double I[3] = {p->cx_ixx, p->cx_iyy, p->cx_izz};
    for (int k = 0; k < 3; k++) {
        M[k] -= p->cx_rdamp * w->w[k];
    }
    double Fn[3];
    quat_rotate(w->q, F, Fn);
    double acc[3];
    for (int k = 0; k < 3; k++) {
        acc[k] = (Fn[k] - p->cx_drag * w->vel[k]) / m;
    }
    acc[2] += SIM_G;
    bool lift_off = acc[2] < 0.0;
    if (w->on_ground && !lift_off) {
        /* sitting on the skids: the ground carries the weight, holds it level, no slide */
        double e[3];
        physics_euler(w, e);
        double hy = 0.5 * e[2];
        w->q[0] = cos(hy);
        w->q[1] = 0;
        w->q[2] = 0;
        w->q[3] = sin(hy);
        w->vel[0] = w->vel[1] = w->vel[2] = 0;
        w->pos[2] = 0;
        w->w[0] = w->w[1] = 0;
        /* yaw can still turn against skid friction: only if the torque beats it */
        double fr = 0.3 * m * SIM_G * 0.1;
        double mz = fabs(M[2]) > fr ? M[2] - copysign(fr, M[2]) : 0.0;
        w->w[2] += dt * mz / I[2];
        if (mz == 0.0) {
            w->w[2] = 0.0;
        }
        double dq[4];
        double hz = 0.5 * w->w[2] * dt;
        dq[0] = w->q[0] * cos(hz) - w->q[3] * sin(hz);
        dq[3] = w->q[3] * cos(hz) + w->q[0] * sin(hz);
        w->q[0] = dq[0];
        w->q[3] = dq[3];
        double g_ned[3] = {0, 0, -SIM_G}; /* specific force: the ground pushes up */
        quat_rotate_inv(w->q, g_ned, w->f_body);
        return;
    }
    w->on_ground = false;
    /* translational: semi-implicit Euler */
    for (int k = 0; k < 3; k++) {
        w->vel[k] += acc[k] * dt;
        w->pos[k] += w->vel[k] * dt;
    }
    double sf_n[3] = {acc[0], acc[1], acc[2] - SIM_G};
    quat_rotate_inv(w->q, sf_n, w->f_body);
    /* rotational: I w' = M - w x I w */
    double Iw[3] = {I[0] * w->w[0], I[1] * w->w[1], I[2] * w->w[2]};
    double wx[3] = {w->w[1] * Iw[2] - w->w[2] * Iw[1], w->w[2] * Iw[0] - w->w[0] * Iw[2],
                    w->w[0] * Iw[1] - w->w[1] * Iw[0]};
    for (int k = 0; k < 3; k++) {
        w->w[k] += dt * (M[k] - wx[k]) / I[k];
    }
    /* q' = 0.5 q (0, w) */
    double qw = w->q[0], qx = w->q[1], qy = w->q[2], qz = w->q[3];
    double ox = w->w[0], oy = w->w[1], oz = w->w[2];
    w->q[0] += 0.5 * dt * (-qx * ox - qy * oy - qz * oz);
    w->q[1] += 0.5 * dt * (qw * ox + qy * oz - qz * oy);
    w->q[2] += 0.5 * dt * (qw * oy - qx * oz + qz * ox);
    w->q[3] += 0.5 * dt * (qw * oz + qx * oy - qy * ox);
    double nq = sqrt(w->q[0] * w->q[0] + w->q[1] * w->q[1] + w->q[2] * w->q[2] + w->q[3] * w->q[3]);
    for (int k = 0; k < 4; k++) {
        w->q[k] /= nq;
    }
    /* ground contact: touching down ends the flight (inelastic skids) */
    if (w->pos[2] >= 0.0 && w->vel[2] >= 0.0) {
        w->pos[2] = 0.0;
        w->on_ground = true;
        w->vel[0] = w->vel[1] = w->vel[2] = 0.0;
        w->w[0] = w->w[1] = 0.0;
    }
}

void physics_step(sim_world *w, const sim_params *p, sim_rig rig, double dt)
{
    w->t += dt;
    switch (rig) {
    case SIM_RIG_STILL:
        rotors_step(w, p, dt, false);
        w->f_body[0] = w->f_body[1] = 0.0;
        w->f_body[2] = -SIM_G;
        break;
    case SIM_RIG_STAND:
        rotors_step(w, p, dt, true);
        /* the stand holds the board level: gravity only */
        w->f_body[0] = w->f_body[1] = 0.0;
        w->f_body[2] = -SIM_G;
        w->load[0] = w->rotor[0].thrust + w->rotor[1].thrust + w->ext_load[0];
        w->load[1] = w->rotor[0].torque + w->rotor[1].torque + w->ext_load[1];
        break;
    case SIM_RIG_COAXIAL:
        rotors_step(w, p, dt, false);
        coaxial_step(w, p, dt);
        break;
    }
}

double physics_sonar_range(const sim_world *w, const sim_params *p, sim_rig rig)
{
    if (rig != SIM_RIG_COAXIAL) {
        return p->site_sonar;
    }
    /* body z axis in NED; the sonar looks down along it */
    double z[3] = {0, 0, 1}, zn[3];
    quat_rotate(w->q, z, zn);
    if (zn[2] < 0.2) {
        return -1.0; /* looking at the sky or nearly sideways: no echo */
    }
    double h = -w->pos[2] + 0.05; /* sensor 5 cm above the skids */
    return h / zn[2];
}
