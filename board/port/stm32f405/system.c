/*
 * Watchdog (IWDG, RM0090 21), reset cause (RCC_CSR, 7.3.21), reboot and
 * reboot into the ROM bootloader, the chip's serial number (unique id,
 * 39.1), the image location and the words that survive a reset.
 */
#include "port.h"
#include "regs.h"
#include "startup.h"

#define IMAGE_BASE 0x08000000u
#define IMAGE_MAX_SIZE (1024u * 1024u) /* STM32F405xG: 1 MiB (DS8626 Table 2) */
#define IWDG_TIMEOUT_MIN_MS 1u
#define IWDG_TIMEOUT_MAX_MS 32000u /* /256 and 0xFFF at 32 kHz = 32.8 s (21.3.3 Table 107) */
#define IWDG_SR_TIMEOUT_US 50000u  /* PVU/RVU clear within 5 LSI periods... at 17 kHz: 0.3 ms */

static hal_reset_cause cause = HAL_RESET_UNKNOWN;
static bool watchdog_on;
static char note[201]; /* a TEXT carries up to 200 bytes */

void hal_watchdog_start(uint32_t timeout_ms)
{
    if (timeout_ms < IWDG_TIMEOUT_MIN_MS) {
        timeout_ms = IWDG_TIMEOUT_MIN_MS;
    }
    if (timeout_ms > IWDG_TIMEOUT_MAX_MS) {
        timeout_ms = IWDG_TIMEOUT_MAX_MS;
    }
    uint32_t pr = 0; /* prescaler 4 << pr */
    uint32_t rlr = 0;
    for (pr = 0; pr <= 6u; pr++) {
        rlr = (timeout_ms * (IWDG_LSI_HZ / 1000u)) / (4u << pr);
        if (rlr <= 0xFFFu) {
            break;
        }
    }
    if (rlr == 0u) {
        rlr = 1u;
    }
    if (rlr > 0xFFFu) {
        rlr = 0xFFFu;
    }
    IWDG_KR = IWDG_KEY_START; /* starts LSI and the counter (21.3.2) */
    IWDG_KR = IWDG_KEY_UNLOCK;
    IWDG_PR = pr;
    IWDG_RLR = rlr - 1u;
    (void)port_wait(&IWDG_SR, 3u, 0u, IWDG_SR_TIMEOUT_US); /* PVU, RVU: values taken */
    IWDG_KR = IWDG_KEY_RELOAD;
    watchdog_on = true;
}

void hal_watchdog_kick(void)
{
    if (watchdog_on) {
        IWDG_KR = IWDG_KEY_RELOAD;
    }
}

hal_reset_cause hal_reset_cause_get(void)
{
    return cause;
}

void hal_reboot(void)
{
    __asm volatile("dsb" ::: "memory");
    SCB_AIRCR = SCB_AIRCR_VECTKEY | SCB_AIRCR_SYSRESETREQ; /* PM0214 4.4.5 */
    __asm volatile("dsb" ::: "memory");
    for (;;) {
    }
}

void hal_reboot_to_bootloader(void)
{
    port_noinit.boot_request = PORT_BOOT_REQUEST_MAGIC; /* Reset_Handler takes it from here */
    hal_reboot();
}

uint32_t hal_board_serial(void)
{
    /* An emulator without an RCC has no system memory either (QEMU maps
     * nothing at 0x1FFF7A10 and a read locks the core up): no id there. */
    if (port_clock()->source == PORT_CLOCK_UNMODELLED) {
        return 0u;
    }
    /* FNV-1a over the 96-bit unique id: every bit of it moves the result. */
    uint32_t h = 2166136261u;
    for (uint32_t i = 0; i < 3u; i++) {
        uint32_t w = REG32(UID_BASE + 4u * i);
        for (uint32_t k = 0; k < 4u; k++) {
            h = (h ^ ((w >> (8u * k)) & 0xFFu)) * 16777619u;
        }
    }
    return h;
}

const uint8_t *hal_image_base(void)
{
    return (const uint8_t *)(uintptr_t)IMAGE_BASE;
}

uint32_t hal_image_max_size(void)
{
    return IMAGE_MAX_SIZE;
}

uint32_t *hal_noinit_words(size_t *count)
{
    if (count != NULL) {
        *count = PORT_NOINIT_APP_WORDS;
    }
    return port_noinit.app;
}

static void read_reset_cause(void)
{
    uint32_t csr = RCC_CSR;
    bool from_rom = port_noinit.boot_request == PORT_BOOT_ENTERED_MAGIC;
    port_noinit.boot_request = 0u;
    if ((csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF)) != 0u) {
        cause = HAL_RESET_WATCHDOG;
    } else if ((csr & RCC_CSR_PORRSTF) != 0u) {
        cause = HAL_RESET_POWER_ON; /* POR also sets PINRSTF and BORRSTF */
    } else if ((csr & RCC_CSR_BORRSTF) != 0u) {
        cause = HAL_RESET_BROWNOUT;
    } else if (from_rom) {
        cause = HAL_RESET_BOOTLOADER_RETURN; /* back from the ROM by Go or by NRST */
    } else if ((csr & RCC_CSR_SFTRSTF) != 0u) {
        cause = HAL_RESET_SOFTWARE;
    } else if ((csr & RCC_CSR_PINRSTF) != 0u) {
        cause = HAL_RESET_PIN;
    } else {
        cause = HAL_RESET_UNKNOWN; /* no flag at all: an emulator's RCC */
    }
    RCC_CSR |= RCC_CSR_RMVF;
}

/* Text of v in base 10 or 16 (lower case), in out[11]. */
static const char *u32_text(uint32_t v, uint32_t base, char out[11])
{
    char *p = out + 10;
    *p = '\0';
    do {
        uint32_t d = v % base;
        *--p = (char)(d < 10u ? '0' + d : 'a' + (d - 10u));
        v /= base;
    } while (v != 0u && p > out);
    return p;
}

static size_t append(size_t n, const char *s)
{
    while (*s != '\0' && n + 1u < sizeof note) {
        note[n++] = *s++;
    }
    note[n] = '\0';
    return n;
}

void port_system_init(void)
{
    read_reset_cause();
    size_t n = 0;
    const port_clocks *c = port_clock();
    if (c->source != PORT_CLOCK_HSE_PLL) {
        n = append(n, "clock: ");
        n = append(n, port_clock_name(c->source));
    }
    if (port_gpio_unmodelled()) {
        n = append(n, n > 0u ? "; GPIO silent: pads read their pulls" : "GPIO silent: pads read their pulls");
    }
    if (!port_can_present()) {
        n = append(n, n > 0u ? "; CAN absent" : "CAN absent");
    }
    if (port_noinit.fault_magic == PORT_FAULT_MAGIC) {
        if (n > 0u) {
            n = append(n, "; ");
        }
        if (port_noinit.fault_kind == 2u) {
            /* NMI: the clock security system saw the HSE stop (RM0090 6.2.7);
             * the timers ran from the wrong clock, so the port reset. */
            n = append(n, "reset after the HSE clock failed (CSS)");
        } else {
            char hex[11];
            n = append(n, "reset after a fault, exception ");
            n = append(n, u32_text(port_noinit.fault_kind, 10u, hex));
            n = append(n, " at pc 0x");
            n = append(n, u32_text(port_noinit.fault_pc, 16u, hex));
            n = append(n, " cfsr 0x");
            n = append(n, u32_text(port_noinit.fault_cfsr, 16u, hex));
        }
        port_noinit.fault_magic = 0u;
    }
}

const char *port_boot_note(void)
{
    return note;
}
