/* The forwarder's IMU path in C (optional: attitude.py and mavlink.py fall back
 * to their Python code when this module is not built; `make forward-ext`).
 *
 * - Mahony: the attitude filter of attitude.py (PyMahony there is the reference),
 *   the same operations in the same order on IEEE doubles (C11 without
 *   -ffast-math, so no contraction into fused multiply-adds), so the two give the
 *   same bits; the tests run both on the same samples and compare them.
 * - imu(): one IMU sample into its MAVLink 2 messages, as
 *   MavlinkTranslator._imu_one writes them: SCALED_IMU or HIGHRES_IMU, the
 *   filter's update, ATTITUDE; packed with the header, the trailing zeros of
 *   the payload cut (MAVLink 2 truncation) and the CRC-16/MCRF4XX with the
 *   message's CRC_EXTRA. Unsigned only: a signing forwarder uses the Python path.
 *
 * Why C: at 1 kHz the IMU is the forwarder's every read, and what an IMU sample
 * waits for before its datagram leaves. In the reader thread, with its caches
 * cold after each wait, the Python translation took about 20 us of a quiet
 * 2-core VM per sample; this is one call.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

/* ------------------------------------------------------------------ filter */

#define MAX_DT_S 0.1
#define ACCEL_LO 0.5
#define ACCEL_HI 1.5
#define G 9.80665

typedef struct {
    PyObject_HEAD
    double q0, q1, q2, q3, bx, by, bz, kp, ki;
    long long t_us;
    int has_t;
    long long samples;
} Mahony;

static void mahony_reset(Mahony *m) {
    m->q0 = 1.0;
    m->q1 = m->q2 = m->q3 = 0.0;
    m->bx = m->by = m->bz = 0.0;
    m->has_t = 0;
    m->t_us = 0;
    m->samples = 0;
}

static void level_from(Mahony *m, double ax, double ay, double az) {
    double norm = sqrt(ax * ax + ay * ay + az * az);
    if (!(ACCEL_LO * G < norm && norm < ACCEL_HI * G)) return;
    double roll = atan2(-ay, -az);
    double pitch = atan2(ax, sqrt(ay * ay + az * az));
    double cr = cos(roll / 2), sr = sin(roll / 2);
    double cp = cos(pitch / 2), sp = sin(pitch / 2);
    m->q0 = cr * cp;
    m->q1 = sr * cp;
    m->q2 = cr * sp;
    m->q3 = -sr * sp;
}

static void mahony_update(Mahony *m, long long t_us, double ax, double ay, double az, double gx,
                          double gy, double gz) {
    double dt = m->has_t ? (double)(t_us - m->t_us) * 1e-6 : 0.0;
    m->t_us = t_us;
    m->has_t = 1;
    if (m->samples == 0) level_from(m, ax, ay, az);
    m->samples += 1;
    if (!(0.0 < dt && dt <= MAX_DT_S)) return;
    double q0 = m->q0, q1 = m->q1, q2 = m->q2, q3 = m->q3;
    double dx = -ax, dy = -ay, dz = -az;
    double norm = sqrt(dx * dx + dy * dy + dz * dz);
    double ex = 0.0, ey = 0.0, ez = 0.0;
    if (ACCEL_LO * G < norm && norm < ACCEL_HI * G) {
        dx = dx / norm;
        dy = dy / norm;
        dz = dz / norm;
        double vx = 2.0 * (q1 * q3 - q0 * q2);
        double vy = 2.0 * (q0 * q1 + q2 * q3);
        double vz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
        ex = dy * vz - dz * vy;
        ey = dz * vx - dx * vz;
        ez = dx * vy - dy * vx;
        if (m->ki > 0.0) {
            m->bx -= m->ki * ex * dt;
            m->by -= m->ki * ey * dt;
            m->bz -= m->ki * ez * dt;
        }
    }
    double wx = gx - m->bx + m->kp * ex;
    double wy = gy - m->by + m->kp * ey;
    double wz = gz - m->bz + m->kp * ez;
    double h = 0.5 * dt;
    double n0 = q0 + h * (-q1 * wx - q2 * wy - q3 * wz);
    double n1 = q1 + h * (q0 * wx + q2 * wz - q3 * wy);
    double n2 = q2 + h * (q0 * wy - q1 * wz + q3 * wx);
    double n3 = q3 + h * (q0 * wz + q1 * wy - q2 * wx);
    double inv = 1.0 / sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3);
    m->q0 = n0 * inv;
    m->q1 = n1 * inv;
    m->q2 = n2 * inv;
    m->q3 = n3 * inv;
}

static void mahony_euler(const Mahony *m, double *roll, double *pitch, double *yaw) {
    double q0 = m->q0, q1 = m->q1, q2 = m->q2, q3 = m->q3;
    *roll = atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2));
    double s = 2.0 * (q0 * q2 - q3 * q1);
    *pitch = asin(s > 1.0 ? 1.0 : s < -1.0 ? -1.0 : s);
    *yaw = atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3));
}

static int Mahony_init(Mahony *self, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"kp", "ki", NULL};
    double kp = 2.0, ki = 0.05; /* attitude.DEFAULT_KP, DEFAULT_KI: a test holds them equal */
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "|dd", kwlist, &kp, &ki)) return -1;
    self->kp = kp;
    self->ki = ki;
    mahony_reset(self);
    return 0;
}

static PyObject *Mahony_reset(Mahony *self, PyObject *Py_UNUSED(ignored)) {
    mahony_reset(self);
    Py_RETURN_NONE;
}

static PyObject *Mahony_update(Mahony *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "update(t_us, ax, ay, az, gx, gy, gz)");
        return NULL;
    }
    long long t = PyLong_AsLongLong(args[0]);
    if (t == -1 && PyErr_Occurred()) return NULL;
    double v[6];
    for (int i = 0; i < 6; i++) {
        v[i] = PyFloat_AsDouble(args[i + 1]);
        if (v[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    mahony_update(self, t, v[0], v[1], v[2], v[3], v[4], v[5]);
    Py_RETURN_NONE;
}

static PyObject *Mahony_euler(Mahony *self, PyObject *Py_UNUSED(ignored)) {
    double r, p, y;
    mahony_euler(self, &r, &p, &y);
    return Py_BuildValue("(ddd)", r, p, y);
}

static PyObject *Mahony_rates(Mahony *self, PyObject *args) {
    double gx, gy, gz;
    if (!PyArg_ParseTuple(args, "ddd", &gx, &gy, &gz)) return NULL;
    return Py_BuildValue("(ddd)", gx - self->bx, gy - self->by, gz - self->bz);
}

static PyObject *Mahony_get_t_us(Mahony *self, void *Py_UNUSED(closure)) {
    if (!self->has_t) Py_RETURN_NONE;
    return PyLong_FromLongLong(self->t_us);
}

static PyMethodDef Mahony_methods[] = {
    {"reset", (PyCFunction)Mahony_reset, METH_NOARGS, "Back to level, no bias, no samples."},
    {"update", (PyCFunction)(void (*)(void))Mahony_update, METH_FASTCALL,
     "update(t_us, ax, ay, az, gx, gy, gz): one IMU sample (us; m/s^2; rad/s; body FRD)."},
    {"euler", (PyCFunction)Mahony_euler, METH_NOARGS, "(roll, pitch, yaw) in rad, Z-Y-X."},
    {"rates", (PyCFunction)Mahony_rates, METH_VARARGS, "Body rates with the bias removed."},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Mahony_members[] = {
    {"q0", T_DOUBLE, offsetof(Mahony, q0), 0, NULL},
    {"q1", T_DOUBLE, offsetof(Mahony, q1), 0, NULL},
    {"q2", T_DOUBLE, offsetof(Mahony, q2), 0, NULL},
    {"q3", T_DOUBLE, offsetof(Mahony, q3), 0, NULL},
    {"bx", T_DOUBLE, offsetof(Mahony, bx), 0, NULL},
    {"by", T_DOUBLE, offsetof(Mahony, by), 0, NULL},
    {"bz", T_DOUBLE, offsetof(Mahony, bz), 0, NULL},
    {"kp", T_DOUBLE, offsetof(Mahony, kp), 0, NULL},
    {"ki", T_DOUBLE, offsetof(Mahony, ki), 0, NULL},
    {"samples", T_LONGLONG, offsetof(Mahony, samples), 0, NULL},
    {NULL, 0, 0, 0, NULL},
};

static PyGetSetDef Mahony_getset[] = {
    {"t_us", (getter)Mahony_get_t_us, NULL, "Board time of the last sample (None before).",
     NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject MahonyType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rotorlink.forward._fastmav.Mahony",
    .tp_basicsize = sizeof(Mahony),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "Mahony's explicit complementary filter (see rotorlink.forward.attitude).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Mahony_init,
    .tp_methods = Mahony_methods,
    .tp_members = Mahony_members,
    .tp_getset = Mahony_getset,
};

/* ----------------------------------------------------------------- packing */

typedef struct {
    uint32_t id;
    uint8_t crc_extra;
} mav_msg_t;

static mav_msg_t msg_scaled, msg_highres, msg_attitude;
static double acc_mg, gyro_mrad, acc_scale, gyro_scale, temp_scale, temp_offset;
static unsigned highres_fields;
static int ready;

/* CRC-16/MCRF4XX, MAVLink's X.25 (crc_accumulate of mavlink_helpers.h) */
static uint16_t crc_x25(uint16_t crc, const uint8_t *p, size_t n) {
    while (n--) {
        uint8_t tmp = (uint8_t)(*p++ ^ (uint8_t)(crc & 0xFFu));
        tmp = (uint8_t)(tmp ^ (uint8_t)(tmp << 4));
        crc = (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (tmp >> 4));
    }
    return crc;
}

static void put_u16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static void put_f32(uint8_t *p, double v) {
    float f = (float)v;
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    put_u32(p, u);
}

/* One MAVLink 2 frame of `payload` (n bytes, trailing zeros cut here, at least
 * one byte kept), on `*seq` (moved on). */
static PyObject *frame(const mav_msg_t *msg, const uint8_t *payload, size_t n, int *seq,
                       int sysid, int compid) {
    while (n > 1 && payload[n - 1] == 0) n--;
    uint8_t buf[10 + 255 + 2];
    buf[0] = 0xFD;
    buf[1] = (uint8_t)n;
    buf[2] = 0; /* incompat_flags: unsigned */
    buf[3] = 0;
    buf[4] = (uint8_t)*seq;
    buf[5] = (uint8_t)sysid;
    buf[6] = (uint8_t)compid;
    buf[7] = (uint8_t)msg->id;
    buf[8] = (uint8_t)(msg->id >> 8);
    buf[9] = (uint8_t)(msg->id >> 16);
    memcpy(buf + 10, payload, n);
    uint16_t crc = crc_x25(0xFFFF, buf + 1, 9 + n);
    crc = crc_x25(crc, &msg->crc_extra, 1);
    put_u16(buf + 10 + n, crc);
    *seq = (*seq + 1) & 0xFF;
    return PyBytes_FromStringAndSize((const char *)buf, (Py_ssize_t)(12 + n));
}

/* mavlink.py's _clamp16: Python's round() (half to even: nearbyint in the
 * default rounding mode), then the int16 range */
static int16_t clamp16(double v) {
    double r = nearbyint(v);
    if (r < -32768.0) return -32768;
    if (r > 32767.0) return 32767;
    return (int16_t)r;
}

static int as_ll(PyObject *o, long long *out) {
    *out = PyLong_AsLongLong(o);
    return !(*out == -1 && PyErr_Occurred());
}

/* imu(att, kind, want_attitude, seq, sysid, compid, t_ms, t_us, ax, ay, az, gx, gy,
 *     gz, temp) -> (imu_frame | None, attitude_frame | None, yaw_cdeg, seq)
 * kind: 0 no IMU message, 1 SCALED_IMU, 2 HIGHRES_IMU; raw board integers */
static PyObject *imu(PyObject *Py_UNUSED(mod), PyObject *const *args, Py_ssize_t nargs) {
    if (!ready) {
        PyErr_SetString(PyExc_RuntimeError, "_fastmav.setup() was not called");
        return NULL;
    }
    if (nargs != 15 || !PyObject_TypeCheck(args[0], &MahonyType)) {
        PyErr_SetString(PyExc_TypeError,
                        "imu(att, kind, want_attitude, seq, sysid, compid, t_ms, t_us, "
                        "ax, ay, az, gx, gy, gz, temp)");
        return NULL;
    }
    Mahony *att = (Mahony *)args[0];
    long long v[14];
    for (int i = 0; i < 14; i++)
        if (!as_ll(args[i + 1], &v[i])) return NULL;
    int kind = (int)v[0], want_att = v[1] != 0, seq = (int)(v[2] & 0xFF);
    int sysid = (int)v[3], compid = (int)v[4];
    uint32_t t_ms = (uint32_t)v[5];
    long long t_us = v[6];
    double ax = (double)v[7], ay = (double)v[8], az = (double)v[9];
    double gx = (double)v[10], gy = (double)v[11], gz = (double)v[12];
    double temp = (double)v[13];
    PyObject *fi = NULL, *fa = NULL;
    uint8_t p[64];
    if (kind == 1) {
        /* SCALED_IMU, wire order: time_boot_ms, x/y/z acc (mG), gyro (mrad/s),
         * mag (0), temperature (cdegC) */
        memset(p, 0, 24);
        put_u32(p, t_ms);
        int16_t w[10] = {clamp16(ax * acc_mg), clamp16(ay * acc_mg), clamp16(az * acc_mg),
                         clamp16(gx * gyro_mrad), clamp16(gy * gyro_mrad),
                         clamp16(gz * gyro_mrad), 0, 0, 0,
                         clamp16((temp * temp_scale + temp_offset) * 100.0)};
        for (int i = 0; i < 10; i++) put_u16(p + 4 + 2 * i, (uint16_t)w[i]);
        fi = frame(&msg_scaled, p, 24, &seq, sysid, compid);
    } else if (kind == 2) {
        if (t_us < 0) { /* as struct.pack("<Q", ...) refuses it on the Python path */
            PyErr_SetString(PyExc_OverflowError, "HIGHRES_IMU.time_usec: negative board time");
            return NULL;
        }
        /* HIGHRES_IMU, wire order: time_usec, 13 floats (acc, gyro, mag, abs and diff
         * pressure, pressure_alt, temperature), fields_updated, id */
        memset(p, 0, 63);
        uint64_t tu = (uint64_t)t_us;
        for (int i = 0; i < 8; i++) p[i] = (uint8_t)(tu >> (8 * i));
        double f[13] = {ax * acc_scale, ay * acc_scale, az * acc_scale, gx * gyro_scale,
                        gy * gyro_scale, gz * gyro_scale, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                        temp * temp_scale + temp_offset};
        for (int i = 0; i < 13; i++) put_f32(p + 8 + 4 * i, f[i]);
        put_u16(p + 60, (uint16_t)highres_fields);
        p[62] = 0;
        fi = frame(&msg_highres, p, 63, &seq, sysid, compid);
    }
    if (kind && fi == NULL) return NULL;
    double fgx = gx * gyro_scale, fgy = gy * gyro_scale, fgz = gz * gyro_scale;
    mahony_update(att, t_us, ax * acc_scale, ay * acc_scale, az * acc_scale, fgx, fgy, fgz);
    long yaw_cdeg = -1;
    if (want_att) {
        double roll, pitch, yaw;
        mahony_euler(att, &roll, &pitch, &yaw);
        /* int(math.degrees(yaw) * 100.0) % 36000: degrees is x * (180 / pi),
         * int() truncates, Python's % is never negative here */
        yaw_cdeg = (long)(yaw * (180.0 / 3.14159265358979323846) * 100.0) % 36000;
        if (yaw_cdeg < 0) yaw_cdeg += 36000;
        /* ATTITUDE, wire order: time_boot_ms, roll, pitch, yaw, rates */
        put_u32(p, t_ms);
        double f[6] = {roll, pitch, yaw, fgx - att->bx, fgy - att->by, fgz - att->bz};
        for (int i = 0; i < 6; i++) put_f32(p + 4 + 4 * i, f[i]);
        fa = frame(&msg_attitude, p, 28, &seq, sysid, compid);
        if (fa == NULL) {
            Py_XDECREF(fi);
            return NULL;
        }
    }
    if (fi == NULL) fi = Py_NewRef(Py_None);
    if (fa == NULL) fa = Py_NewRef(Py_None);
    return Py_BuildValue("(NNli)", fi, fa, yaw_cdeg, seq);
}

/* setup(scaled, highres, attitude, scales, highres_fields): each message as
 * (id, crc_extra) from pymavlink's definition; scales as (acc_mg, gyro_mrad,
 * acc_scale, gyro_scale, temp_scale, temp_offset) */
static PyObject *setup(PyObject *Py_UNUSED(mod), PyObject *args) {
    unsigned s_id, s_crc, h_id, h_crc, a_id, a_crc;
    if (!PyArg_ParseTuple(args, "(II)(II)(II)(dddddd)I", &s_id, &s_crc, &h_id, &h_crc, &a_id,
                          &a_crc, &acc_mg, &gyro_mrad, &acc_scale, &gyro_scale, &temp_scale,
                          &temp_offset, &highres_fields))
        return NULL;
    msg_scaled = (mav_msg_t){s_id, (uint8_t)s_crc};
    msg_highres = (mav_msg_t){h_id, (uint8_t)h_crc};
    msg_attitude = (mav_msg_t){a_id, (uint8_t)a_crc};
    ready = 1;
    Py_RETURN_NONE;
}

static PyMethodDef module_methods[] = {
    {"setup", setup, METH_VARARGS, "The MAVLink definitions and the board's IMU scales."},
    {"imu", (PyCFunction)(void (*)(void))imu, METH_FASTCALL,
     "One IMU sample into its MAVLink messages (see the module's source)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fastmav", "The forwarder's IMU path in C.", -1, module_methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fastmav(void) {
    if (PyType_Ready(&MahonyType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&MahonyType);
    if (PyModule_AddObject(m, "Mahony", (PyObject *)&MahonyType) < 0) {
        Py_DECREF(&MahonyType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
