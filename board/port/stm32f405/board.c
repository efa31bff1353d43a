/* Chip bring-up shared by the product image (main.c) and the port self-test
 * image (selftest.c): clocks first, then every peripheral the HAL serves. */
#include "port.h"

void port_board_init(void)
{
    port_clock_init();
    port_time_init();
    port_gpio_init(); /* outputs at their pin-map level, PWM pins low */
    port_exti_init();
    port_uart_init();
    port_spi_init();
    port_pwm_init();
    port_capture_init();
    port_adc_init();
    (void)port_can_init();
    port_system_init();
}
