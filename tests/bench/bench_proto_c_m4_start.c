/* Bare-metal startup for the Cortex-M4 benchmarks (bench_proto_c_m4*.c) on
 * QEMU's netduinoplus2: vector table, .data/.bss set-up, main(), and exit
 * through ARM semihosting so QEMU stops with main's status. */
#include <stdint.h>

int main(void);
void bench_mark(void);
void reset_handler(void);

/* The benchmark counts instructions between calls of this function. */
__attribute__((noinline, used)) void bench_mark(void)
{
    __asm__ volatile("" ::: "memory");
}

static void semihost_exit(uint32_t code)
{
    /* SYS_EXIT (0x18) with ADP_Stopped_ApplicationExit or RunTimeErrorUnknown */
    uint32_t reason = code == 0 ? 0x20026u : 0x20023u;
    register uint32_t r0 __asm__("r0") = 0x18u;
    register uint32_t r1 __asm__("r1") = reason;
    __asm__ volatile("bkpt 0xab" : : "r"(r0), "r"(r1) : "memory");
    for (;;) {
    }
}

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

void reset_handler(void)
{
    /* Full access to CP10/CP11 (the FPU) before any float instruction:
     * CPACR at 0xE000ED88, bits 20-23 (ARMv7-M ARM B3.2.20; PM0214 4.6.1). */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    semihost_exit((uint32_t)main());
}

static void fault_handler(void)
{
    semihost_exit(1);
}

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&_estack), reset_handler, fault_handler, fault_handler,
    fault_handler, fault_handler, fault_handler,
};

