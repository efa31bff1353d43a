/*
 * Compile-time settings of the portable core. Every one can be overridden
 * with -DCFG_...=value; the defaults are what the README documents.
 */
#ifndef CORE_CFG_H
#define CORE_CFG_H

/* ---- identity (used when the image header is not valid) --------------- */
#ifndef CFG_FW_VERSION_MAJOR
#define CFG_FW_VERSION_MAJOR 0
#endif
#ifndef CFG_FW_VERSION_MINOR
#define CFG_FW_VERSION_MINOR 1
#endif
#ifndef CFG_FW_VERSION_PATCH
#define CFG_FW_VERSION_PATCH 0
#endif
#ifndef CFG_BUILD_ID
#define CFG_BUILD_ID 0u
#endif
/* catalogue enum `platform`: 0 STM32F405, 1 HOST_EMULATOR */
#ifndef CFG_PLATFORM
#define CFG_PLATFORM 0
#endif

/* ---- link ---------------------------------------------------------------- */
/* Bytes taken from the host UART per app_poll() pass: a flood of frames
 * cannot starve the rest of the loop (512 B = 5.6 ms of 921600 baud). */
#ifndef CFG_LINK_RX_BUDGET
#define CFG_LINK_RX_BUDGET 512
#endif
/* CAN frames taken per pass (8 bytes each). */
#ifndef CFG_LINK_CAN_RX_BUDGET
#define CFG_LINK_CAN_RX_BUDGET 64
#endif
/* Board-to-host CAN byte ring (segmented into 8-byte frames as mailboxes free). */
#ifndef CFG_LINK_CAN_TX_RING
#define CFG_LINK_CAN_TX_RING 1024
#endif
/* Most telemetry bytes queued for CAN: a reply waits behind at most this
 * much (16 frames, about 1.8 ms of a 1 Mbit/s bus). */
#ifndef CFG_LINK_CAN_TLM_QUEUE
#define CFG_LINK_CAN_TLM_QUEUE 128
#endif
/* CAN ring space kept free by telemetry, so replies (ACK, NACK, HELLO)
 * still fit when telemetry fills the ring. */
#ifndef CFG_LINK_TX_RESERVE
#define CFG_LINK_TX_RESERVE 96
#endif
/* Most telemetry bytes in the USART transmit ring: a reply waits behind at
 * most this much (160 B = 1.74 ms at 921600 baud, 10 bits a byte). It must
 * hold the largest telemetry frame (IMU_BATCH, 112 B on the wire) and keep
 * the line busy between two passes that refill it (the emulator passes
 * every 250 us, 23 B of line time; the chip's loop much more often). */
#ifndef CFG_LINK_UART_TLM_QUEUE
#define CFG_LINK_UART_TLM_QUEUE 160
#endif
/* Core queue of USART telemetry waiting for the ring (unencoded, 2 bytes
 * of header per message): absorbs a pass in which every stream is due at
 * once (about 400 B at the catalogue rates); 1024 B = 11 ms of line. */
#ifndef CFG_LINK_TLM_BUF
#define CFG_LINK_TLM_BUF 1024
#endif

/* ---- arming and failsafe --------------------------------------------------- */
#ifndef CFG_HOLD_MS
#define CFG_HOLD_MS 100
#endif
#ifndef CFG_FAILSAFE_MS
#define CFG_FAILSAFE_MS 300
#endif
/* CONFIG_FAILSAFE limits: 10 ms <= hold_ms < failsafe_ms <= 10 s */
#ifndef CFG_HOLD_MS_MIN
#define CFG_HOLD_MS_MIN 10
#endif
#ifndef CFG_FAILSAFE_MS_MAX
#define CFG_FAILSAFE_MS_MAX 10000
#endif
/* sensor_bit mask required healthy for ARM; default IMU (bit 0). */
#ifndef CFG_ARM_REQUIRED_SENSORS
#define CFG_ARM_REQUIRED_SENSORS 0x0001u
#endif
/* 1: a sensor required by CONFIG_ARMING (default: the IMU) becoming
 * unhealthy while armed triggers the failsafe stage (failsafe values,
 * motors disarmed); 0: it is only reported (TEXT, STATUS). */
#ifndef CFG_SENSOR_FAULT_FAILSAFE
#define CFG_SENSOR_FAULT_FAILSAFE 1
#endif

/* ---- outputs ------------------------------------------------------------------ */
#ifndef CFG_PWM_MIN_US
#define CFG_PWM_MIN_US 500
#endif
#ifndef CFG_PWM_MAX_US
#define CFG_PWM_MAX_US 2500
#endif
#ifndef CFG_PWM_RATE_MIN_HZ
#define CFG_PWM_RATE_MIN_HZ 50
#endif
#ifndef CFG_PWM_SERVO_RATE_MAX_HZ
#define CFG_PWM_SERVO_RATE_MAX_HZ 333
#endif
#ifndef CFG_PWM_MOTOR_RATE_MAX_HZ
#define CFG_PWM_MOTOR_RATE_MAX_HZ 490
#endif
#ifndef CFG_PWM_DEFAULT_RATE_HZ
#define CFG_PWM_DEFAULT_RATE_HZ 50
#endif
/* Channels 0..CFG_OUT_DEFAULT_MOTORS-1 default to motors (ESC), the rest to
 * servos: the stand and coaxial rigs drive ESCs on 0-1 and servos on 2-3. */
#ifndef CFG_OUT_DEFAULT_MOTORS
#define CFG_OUT_DEFAULT_MOTORS 2
#endif

/* ---- telemetry ------------------------------------------------------------------ */
#ifndef CFG_TLM_RATE_MAX_HZ
#define CFG_TLM_RATE_MAX_HZ 1000
#endif

/* ---- watchdog and loop health ---------------------------------------------------- */
/* IWDG timeout. A pass longer than CFG_WDG_PASS_MAX_US is not healthy and
 * does not kick; two such passes in a row (or a hung loop) reset the board. */
#ifndef CFG_WDG_TIMEOUT_MS
#define CFG_WDG_TIMEOUT_MS 50
#endif
#ifndef CFG_WDG_PASS_MAX_US
#define CFG_WDG_PASS_MAX_US 20000
#endif

/* ---- reboot ------------------------------------------------------------------------ */
/* After the ACK of REBOOT: wait for the transmit rings to drain (at most
 * CFG_REBOOT_FLUSH_MAX_US), then CFG_REBOOT_GRACE_US for the last byte to
 * leave the shift register, then reset. */
#ifndef CFG_REBOOT_FLUSH_MAX_US
#define CFG_REBOOT_FLUSH_MAX_US 50000
#endif
#ifndef CFG_REBOOT_GRACE_US
#define CFG_REBOOT_GRACE_US 1000
#endif

/* ---- sensors (driver settings the core chooses) ------------------------------------- */
#ifndef CFG_IMU_ODR_HZ
#define CFG_IMU_ODR_HZ 1000
#endif
/* 2 pulses per revolution: an optical sensor on a two-blade rotor. */
#ifndef CFG_RPM_PULSES_PER_REV
#define CFG_RPM_PULSES_PER_REV 2
#endif
/* Battery divider 10k over 1k (gain 11) and a hall current sensor of
 * 40 mV/A centred on 1650 mV (25 mA per mV). */
#ifndef CFG_POWER_V_GAIN
#define CFG_POWER_V_GAIN 11.0f
#endif
#ifndef CFG_POWER_I_ZERO_MV
#define CFG_POWER_I_ZERO_MV 1650.0f
#endif
#ifndef CFG_POWER_I_MA_PER_MV
#define CFG_POWER_I_MA_PER_MV 25.0f
#endif
/* RC input protocol at boot (rc_protocol: 1 S.BUS, 2 PPM); takeover is off
 * until CONFIG_RC names a switch channel. */
#ifndef CFG_RC_PROTOCOL
#define CFG_RC_PROTOCOL 1
#endif

#endif /* CORE_CFG_H */
