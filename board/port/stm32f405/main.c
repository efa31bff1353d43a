/* The STM32F405 product image's entry: bring up the chip, run the core. */
#include "app.h"
#include "core.h" /* core_text: see docs/requests/stm32.md (an app.h entry asked for) */
#include "port.h"
#include "proto_gen.h"

int main(void)
{
    port_board_init();
    app_init();
    const char *note = port_boot_note();
    if (note[0] != '\0') {
        /* The user must learn that the board runs degraded (HSI clock: UART
         * baud error, slower loop) or without CAN. */
        core_text(PROTO_SEVERITY_WARNING, note);
    }
    for (;;) {
        app_poll();
    }
}
