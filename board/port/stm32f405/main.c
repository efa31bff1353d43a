/* The STM32F405 port's entry: bring up the chip, then hand over to the core. */
#include "app.h"
#include "port.h"

int main(void)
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
    app_init();
    for (;;) {
        app_poll();
    }
}
