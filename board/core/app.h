/* The firmware's entry points, called by every port's main(). */
#ifndef APP_H
#define APP_H

/* Initialises every module of the core and the drivers. Must fully
 * re-initialise all state, so the host port can call it again to model a
 * reset (watchdog, brown-out, reboot) without reloading the program. */
void app_init(void);

/* One pass of the main loop: drain the link, run drivers, decide outputs,
 * schedule telemetry, kick the watchdog. Never blocks. */
void app_poll(void);

#endif
