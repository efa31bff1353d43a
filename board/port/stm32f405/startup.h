/* The .noinit block shared by startup.c and system.c. */
#ifndef STM32F405_STARTUP_H
#define STM32F405_STARTUP_H

#include <stdint.h>

#define PORT_BOOT_REQUEST_MAGIC 0xB007B007u /* set by hal_reboot_to_bootloader() */
#define PORT_BOOT_ENTERED_MAGIC 0xB0075EE1u /* Reset_Handler went to the ROM */
#define PORT_FAULT_MAGIC 0xFA017ED0u
#define PORT_NOINIT_APP_WORDS 8u

typedef struct {
    uint32_t boot_request;
    uint32_t fault_magic;
    uint32_t fault_kind; /* IPSR of the fault: 3 HardFault, 4 MemManage, ... */
    uint32_t fault_pc;
    uint32_t fault_cfsr;
    uint32_t app[PORT_NOINIT_APP_WORDS]; /* hal_noinit_words() */
} port_noinit_t;

extern port_noinit_t port_noinit;

#endif
