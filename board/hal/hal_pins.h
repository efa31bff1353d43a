/* Logical pins: to be regenerated from hardware/pinmap.toml (same names) by
 * the pin-map generator, which also writes the STM32 port's pin table.
 * Names only here: which pad each one is lives in the pin map. */
#ifndef HAL_PINS_H
#define HAL_PINS_H
typedef enum {
    HAL_PIN_LED_STATUS = 0,
    HAL_PIN_LED_ARMED,
    HAL_PIN_SAFETY_BUTTON,
    HAL_PIN_HX711_0_SCK,
    HAL_PIN_HX711_0_DOUT,
    HAL_PIN_HX711_1_SCK,
    HAL_PIN_HX711_1_DOUT,
    HAL_PIN_SONAR_TRIG,
    HAL_PIN_GPS_RESET,
    HAL_PIN_COUNT
} hal_pin;
#endif
