/*
 * Every tunable of the emulator, one table: name (as in the TOML file,
 * dotted), C field, default, minimum, maximum, unit/meaning. The Python
 * side reads the table through sim_param_* so names, defaults and ranges
 * live only here. Defaults: the Skybotix CoaX (issue 4) and the sensors'
 * datasheet figures.
 */
#ifndef SIM_PARAMS_H
#define SIM_PARAMS_H

/* X(name, field, default, min, max, doc) */
#define SIM_PARAMS(X) \
    X("rotor.upper.present", up_present, 1, 0, 1, "1 if the rotor exists") \
    X("rotor.upper.k_T", up_kT, 2.26e-5, 1e-12, 1.0, "N s^2: T = k_T Omega^2") \
    X("rotor.upper.k_Q", up_kQ, 9.97e-7, 1e-14, 1.0, "N m s^2: Q = k_Q Omega^2") \
    X("rotor.upper.k_T_pitch", up_kTp, 0.5, -10, 10, "T scale per unit pitch servo") \
    X("rotor.upper.k_Q_pitch", up_kQp, 0.5, -10, 10, "Q scale per unit pitch servo") \
    X("rotor.upper.tau_s", up_tau, 0.05, 1e-3, 10, "s, ESC+motor first-order lag") \
    X("rotor.upper.omega_max", up_wmax, 400, 1, 20000, "rad/s at full throttle, full battery") \
    X("rotor.upper.pulses_per_rev", up_ppr, 2, 1, 64, "tachometer pulses per revolution") \
    X("rotor.upper.spin", up_spin, 1, -1, 1, "+1/-1: sign of the reaction torque") \
    X("rotor.lower.present", lo_present, 1, 0, 1, "1 if the rotor exists") \
    X("rotor.lower.k_T", lo_kT, 3.15e-5, 1e-12, 1.0, "N s^2") \
    X("rotor.lower.k_Q", lo_kQ, 8.97e-7, 1e-14, 1.0, "N m s^2") \
    X("rotor.lower.k_T_pitch", lo_kTp, 0.5, -10, 10, "") \
    X("rotor.lower.k_Q_pitch", lo_kQp, 0.5, -10, 10, "") \
    X("rotor.lower.tau_s", lo_tau, 0.05, 1e-3, 10, "s") \
    X("rotor.lower.omega_max", lo_wmax, 400, 1, 20000, "rad/s") \
    X("rotor.lower.pulses_per_rev", lo_ppr, 2, 1, 64, "") \
    X("rotor.lower.spin", lo_spin, -1, -1, 1, "") \
    X("loadcell.thrust.offset_counts", lc0_off, 8000, -8388608, 8388607, "HX711 counts at zero load") \
    X("loadcell.thrust.scale", lc0_scale, 42000, -1e7, 1e7, "counts per N") \
    X("loadcell.thrust.noise_counts", lc0_noise, 40, 0, 1e6, "rms counts") \
    X("loadcell.thrust.drift_counts_per_s", lc0_drift, 0.5, -1e5, 1e5, "counts/s") \
    X("loadcell.torque.offset_counts", lc1_off, -3000, -8388608, 8388607, "") \
    X("loadcell.torque.scale", lc1_scale, 1.0e6, -1e9, 1e9, "counts per N m") \
    X("loadcell.torque.noise_counts", lc1_noise, 40, 0, 1e6, "") \
    X("loadcell.torque.drift_counts_per_s", lc1_drift, -0.3, -1e5, 1e5, "") \
    X("battery.v_full", bat_vfull, 12.6, 1, 60, "V open circuit, full") \
    X("battery.v_empty", bat_vempty, 10.5, 0.5, 60, "V open circuit, empty") \
    X("battery.r_internal", bat_r, 0.05, 0, 10, "ohm") \
    X("battery.capacity_mah", bat_cap, 2200, 1, 1e6, "mAh") \
    X("battery.motor_eff", bat_eff, 0.7, 0.05, 1, "shaft power / electrical power") \
    X("battery.i_idle", bat_iidle, 0.3, 0, 100, "A drawn by the electronics") \
    X("adc.v_gain", adc_vgain, 11, 1, 100, "battery V / pin V (10k over 1k)") \
    X("adc.i_zero_mv", adc_izero, 1650, 0, 3300, "current sensor mV at 0 A") \
    X("adc.i_mv_per_a", adc_imvpa, 40, 0.1, 1000, "current sensor mV per A") \
    X("coaxial.mass", cx_mass, 0.302, 0.01, 100, "kg") \
    X("coaxial.Ixx", cx_ixx, 1.837e-3, 1e-7, 100, "kg m^2") \
    X("coaxial.Iyy", cx_iyy, 1.837e-3, 1e-7, 100, "kg m^2") \
    X("coaxial.Izz", cx_izz, 2.78e-4, 1e-7, 100, "kg m^2") \
    X("coaxial.d", cx_d, 0.08, 0, 2, "m, centre of mass to the rotors") \
    X("coaxial.servo_range_rad", cx_servo, 0.26, 0, 1.2, "cyclic angle at servo +-1") \
    X("coaxial.drag", cx_drag, 0.1, 0, 100, "N per m/s, linear") \
    X("coaxial.rate_damping", cx_rdamp, 2e-3, 0, 10, "N m per rad/s (flybar, rotor damping)") \
    X("site.lat", site_lat, 31.2164742, -89, 89, "deg, home") \
    X("site.lon", site_lon, 121.5475685, -180, 180, "deg, home") \
    X("site.height", site_h, 12.0, -500, 9000, "m above the ellipsoid") \
    X("site.sonar_range", site_sonar, 1.20, 0, 10, "m, still and stand rigs") \
    X("site.temperature", site_temp, 25.0, -40, 85, "degC") \
    X("noise.accel", n_accel, 0.02, 0, 10, "m/s^2 rms") \
    X("noise.gyro", n_gyro, 0.002, 0, 10, "rad/s rms") \
    X("noise.accel_bias", n_abias, 0.05, 0, 10, "m/s^2, max |bias| per axis") \
    X("noise.gyro_bias", n_gbias, 0.003, 0, 10, "rad/s, max |bias| per axis") \
    X("noise.gps_h", n_gpsh, 0.8, 0, 100, "m rms horizontal error") \
    X("noise.gps_v", n_gpsv, 1.5, 0, 100, "m rms vertical error") \
    X("noise.gps_vel", n_gpsvel, 0.05, 0, 10, "m/s rms") \
    X("noise.sonar", n_sonar, 0.005, 0, 1, "m rms") \
    X("noise.vibration", n_vib, 0.0, 0, 100, "m/s^2 rms accel per (1000 rad/s)^2 of rotor speed") \
    X("gps.baud", gps_baud, 38400, 4800, 921600, "receiver power-on baud (M10 default 38400)") \
    X("gps.nmea_only", gps_nmea_only, 0, 0, 1, "1: an NMEA-only receiver that ignores UBX configuration") \
    X("rc.protocol", rc_proto, 1, 0, 2, "0 none, 1 S.BUS, 2 PPM") \
    X("rc.takeover_channel", rc_tko, 4, 0, 15, "receiver channel of the pilot's switch") \
    X("sensors.imu", s_imu, 1, 0, 1, "1 fitted") \
    X("sensors.gps", s_gps, 1, 0, 1, "") \
    X("sensors.sonar", s_sonar, 1, 0, 1, "") \
    X("sensors.loadcells", s_lc, -1, -1, 1, "-1: the rig decides (stand only)") \
    X("link.baud", link_baud, 921600, 1200, 4000000, "host adapter baud") \
    X("engine.tick_us", tick_us, 250, 10, 1000, "main-loop pass period in board time") \
    X("engine.physics_us", phys_us, 1000, 100, 10000, "physics step")

#endif
