/* The firmware's entry points, called by every port's main(). */
#ifndef APP_H
#define APP_H

#include <stdint.h>

/* Initialises every module of the core and the drivers. Must fully
 * re-initialise all state, so the host port can call it again to model a
 * reset (watchdog, brown-out, reboot) without reloading the program. */
void app_init(void);

/* One pass of the main loop: drain the link, run drivers, decide outputs,
 * schedule telemetry, kick the watchdog. Never blocks. */
void app_poll(void);

/* Queues one TEXT (severity: catalogue `severity`, 3 ERROR .. 7 DEBUG) on
 * every active link, for a port's own notices (clock fallback, a missing
 * peripheral). Call after app_init(); text is UTF-8, at most 200 bytes are
 * sent. Never blocks: dropped and counted if the ring is full. */
void app_notice(uint8_t severity, const char *text);

#endif
