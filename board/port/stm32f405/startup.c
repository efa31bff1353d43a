/*
 * Startup: the vector table (RM0090 10.1.3 Table 61: 16 system exceptions +
 * 82 interrupts = 0x188 bytes), Reset_Handler, the path into the ROM
 * bootloader, and the fault handlers.
 *
 * Reset_Handler first checks the bootloader request word in .noinit: the
 * firmware reaches system memory by setting it and resetting, so the
 * bootloader starts from a chip with every peripheral at its reset state
 * (AN2606 "STM32 microcontroller system memory boot mode", 2.1: the
 * bootloader expects reset-state clocks and peripherals). It then loads the
 * MSP from 0x1FFF0000 and jumps to the reset vector at 0x1FFF0004.
 */
#include <stdint.h>
#include <string.h>

#include "regs.h"
#include "startup.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern int main(void);

/* Survives resets: not copied, not zeroed. */
__attribute__((section(".noinit"))) port_noinit_t port_noinit;

void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);

static void jump_to_bootloader(void)
{
    RCC_APB2ENR |= RCC_APB2ENR_SYSCFGEN;
    SYSCFG_MEMRMP = 1u; /* RM0090 9.2.1: system flash mapped at 0x00000000 */
    uint32_t sp = REG32(SYSTEM_MEMORY_BASE);
    uint32_t pc = REG32(SYSTEM_MEMORY_BASE + 4u);
    __asm volatile("msr msp, %0\n\tbx %1" : : "r"(sp), "r"(pc) : "memory");
    for (;;) {
    }
}

void Reset_Handler(void)
{
    if (port_noinit.boot_request == PORT_BOOT_REQUEST_MAGIC) {
        port_noinit.boot_request = PORT_BOOT_ENTERED_MAGIC;
        jump_to_bootloader();
    }
    SCB_CPACR |= 0xFu << 20; /* CP10, CP11 full access: the FPU (PM0214 4.6.1) */
    __asm volatile("dsb\n\tisb" ::: "memory");
    SCB_VTOR = 0x08000000u;
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    (void)main();
    for (;;) {
    }
}

/* A fault never leaves an ESC pulse running: stop the PWM timers (their pins
 * go low, which every ESC treats as signal loss), note where it happened, and
 * reset. */
__attribute__((used)) void port_fault(uint32_t *frame, uint32_t kind)
{
    REG32(TIM3_BASE + 0x20u) = 0u; /* TIMx_CCER: outputs off */
    REG32(TIM4_BASE + 0x20u) = 0u;
    port_noinit.fault_magic = PORT_FAULT_MAGIC;
    port_noinit.fault_kind = kind;
    port_noinit.fault_pc = frame[6];
    port_noinit.fault_cfsr = SCB_CFSR;
    __asm volatile("dsb" ::: "memory");
    SCB_AIRCR = SCB_AIRCR_VECTKEY | SCB_AIRCR_SYSRESETREQ;
    for (;;) {
    }
}

/* Picks the stack the exception frame went to (EXC_RETURN bit 2). */
__attribute__((naked)) void HardFault_Handler(void)
{
    __asm volatile("tst lr, #4\n\t"
                   "ite eq\n\t"
                   "mrseq r0, msp\n\t"
                   "mrsne r0, psp\n\t"
                   "mrs r1, ipsr\n\t"
                   "b port_fault\n\t");
}

void Default_Handler(void)
{
    __asm volatile("tst lr, #4\n\t"
                   "ite eq\n\t"
                   "mrseq r0, msp\n\t"
                   "mrsne r0, psp\n\t"
                   "mrs r1, ipsr\n\t"
                   "b port_fault\n\t");
}

#define WEAK_ALIAS __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) WEAK_ALIAS;
void MemManage_Handler(void) WEAK_ALIAS;
void BusFault_Handler(void) WEAK_ALIAS;
void UsageFault_Handler(void) WEAK_ALIAS;
void SVC_Handler(void) WEAK_ALIAS;
void DebugMon_Handler(void) WEAK_ALIAS;
void PendSV_Handler(void) WEAK_ALIAS;
void SysTick_Handler(void) WEAK_ALIAS;
void EXTI4_IRQHandler(void) WEAK_ALIAS;
void CAN1_RX0_IRQHandler(void) WEAK_ALIAS;
void TIM2_IRQHandler(void) WEAK_ALIAS;
void TIM5_IRQHandler(void) WEAK_ALIAS;
void USART1_IRQHandler(void) WEAK_ALIAS;
void USART2_IRQHandler(void) WEAK_ALIAS;
void UART5_IRQHandler(void) WEAK_ALIAS;
void USART6_IRQHandler(void) WEAK_ALIAS;

typedef void (*vector_t)(void);

/* Entries left NULL are reserved slots or interrupts this port never enables
 * in the NVIC (PM0214 4.2.2), so they can never be taken. */

__attribute__((section(".isr_vector"), used)) const vector_t port_vectors[16 + IRQ_COUNT] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16 + IRQ_EXTI4] = EXTI4_IRQHandler,
    [16 + IRQ_CAN1_RX0] = CAN1_RX0_IRQHandler,
    [16 + IRQ_TIM2] = TIM2_IRQHandler,
    [16 + IRQ_USART1] = USART1_IRQHandler,
    [16 + IRQ_USART2] = USART2_IRQHandler,
    [16 + IRQ_TIM5] = TIM5_IRQHandler,
    [16 + IRQ_UART5] = UART5_IRQHandler,
    [16 + IRQ_USART6] = USART6_IRQHandler,
};
