/* Small shared helpers of the emulator's C side. */
#ifndef SIM_SIMMATH_H
#define SIM_SIMMATH_H

#define SIM_PI 3.14159265358979323846
#define SIM_G 9.80665 /* standard gravity, m/s^2 */

static inline double sim_clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

#endif
