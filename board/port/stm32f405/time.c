/*
 * Time base: SysTick at 1 kHz from HCLK (PM0214 4.5), the sub-millisecond
 * part read from its down-counter. TIM2-5 are not used for time: QEMU runs
 * them at a wrong rate, and SysTick exists on every Cortex-M.
 *
 * hal_time_us64() = ms * 1000 + elapsed counts of the current millisecond;
 * a wrap that happened while interrupts were masked is detected through
 * ICSR.PENDSTSET (PM0214 4.4.3).
 */
#include "port.h"
#include "regs.h"

static volatile uint64_t tick_ms;
static uint32_t reload; /* counts per millisecond */

void SysTick_Handler(void)
{
    tick_ms = tick_ms + 1u;
}

uint32_t hal_irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask) : : "memory");
    return primask;
}

void hal_irq_restore(uint32_t state)
{
    __asm volatile("msr primask, %0" : : "r"(state) : "memory");
}

void port_irq_enable(uint32_t irq, uint32_t prio)
{
    NVIC_IPR8(irq) = (uint8_t)(prio << (8u - NVIC_PRIO_BITS));
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

void port_time_init(void)
{
    reload = port_clock()->hclk_hz / 1000u;
    SYST_CSR = 0u;
    SYST_RVR = reload - 1u;
    SYST_CVR = 0u;
    SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu) | ((uint32_t)PORT_PRIO_SYSTICK << (24u + 8u - NVIC_PRIO_BITS));
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

uint64_t hal_time_us64(void)
{
    if (reload == 0u) {
        return 0u; /* before port_time_init(): time has not started */
    }
    uint32_t s = hal_irq_save();
    uint64_t ms = tick_ms;
    uint32_t v1 = SYST_CVR;
    uint32_t pend = SCB_ICSR & SCB_ICSR_PENDSTSET;
    uint32_t v2 = SYST_CVR;
    hal_irq_restore(s);
    uint32_t v = v1;
    if (pend != 0u) {
        ms += 1u; /* wrapped, handler not yet run: v2 is after the wrap */
        v = v2;
    }
    uint32_t elapsed = (reload - 1u) - (v < reload ? v : reload - 1u);
    /* elapsed < reload <= 168000: the product fits 32 bits, no 64-bit division. */
    return ms * 1000u + (elapsed * 1000u) / reload;
}

uint32_t hal_time_us(void)
{
    return (uint32_t)hal_time_us64();
}

void hal_delay_us(uint32_t us)
{
    uint64_t end = hal_time_us64() + us;
    while (hal_time_us64() < end) {
    }
}

volatile uint32_t port_wake;

/* WFI with PRIMASK set (PM0214 3.11.11, 2.3.6): an interrupt that becomes
 * pending after the checks still wakes the core, so none is slept through;
 * it is taken when PRIMASK is restored, then the loop checks again. Only
 * input ends the wait early (port_wake, set by the receive, capture, EXTI
 * and CAN ISRs): a transmit-empty interrupt or a SysTick costs a few
 * instructions here, not a main-loop pass. SysTick (1 kHz) keeps the clock
 * and bounds each WFI to 1 ms; the core's deadline is at most
 * CFG_IDLE_WAIT_MAX_US (1 ms) away, far inside the IWDG period
 * (CFG_WDG_TIMEOUT_MS), and it kicks the watchdog on every pass. */
void hal_wait_until(uint64_t deadline_us)
{
    port_wake = 0u;
    for (;;) {
        uint32_t irq = hal_irq_save();
        bool go_on = port_wake == 0u && hal_time_us64() < deadline_us;
        if (go_on)
            __asm volatile("dsb\n\twfi" : : : "memory");
        hal_irq_restore(irq);
        if (!go_on)
            return;
    }
}
