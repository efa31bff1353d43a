/*
 * Clock tree: HSE 8 MHz crystal -> PLL (M=8, N=336, P=2, Q=7) -> SYSCLK
 * 168 MHz, AHB /1 = 168 MHz, APB1 /4 = 42 MHz (TIM2-5 at 84 MHz), APB2 /2 =
 * 84 MHz, USB/SDIO 48 MHz (RM0090 6.2 / 7.2, Figure 21; limits DS8626 Table 14).
 *
 * Every wait on a ready flag has a timeout. If HSE or the PLL never comes up,
 * the chip stays on HSI 16 MHz with every bus at /1 and the board says so
 * (port_boot_note). If the RCC answers nothing at all (reads 0 even for
 * HSIRDY, which silicon never does while running from HSI: QEMU), the rates
 * are taken from the SysTick calibration value instead.
 */
#include "port.h"
#include "regs.h"

#define HSE_HZ 8000000u
#define HSI_HZ 16000000u
#define PLL_M 8u   /* VCO input 1 MHz (RM0090 7.3.2: 1-2 MHz, 2 MHz limits jitter) */
#define PLL_N 336u /* VCO 336 MHz (100-432 MHz) */
#define PLL_P 2u   /* SYSCLK 168 MHz (field value 0 = /2) */
#define PLL_Q 7u   /* 48 MHz */
#define FLASH_WS_168MHZ 5u /* RM0090 3.5.1 Table 10: 2.7-3.6 V, 150-168 MHz -> 5 WS */

#define HSE_TIMEOUT_US 20000u /* crystal start-up, DS8626 Table 36: tsu(HSE) 2 ms typ */
#define PLL_TIMEOUT_US 2000u  /* PLL lock, DS8626 Table 41: 100 us typ */
#define SWITCH_TIMEOUT_US 1000u

static port_clocks clocks = {
    .source = PORT_CLOCK_HSI, .hclk_hz = HSI_HZ, .pclk1_hz = HSI_HZ,
    .pclk2_hz = HSI_HZ, .tim_apb1_hz = HSI_HZ,
};

bool port_wait(volatile uint32_t *reg, uint32_t mask, uint32_t want, uint32_t us)
{
    /* A pass of this loop takes at least 4 cycles (load, and, compare, branch). */
    uint32_t n = (clocks.hclk_hz / 4000000u) * us + 1u;
    while (n-- > 0u) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return (*reg & mask) == want;
}

static void use_hsi(void)
{
    /* HSI is on from reset; select it and leave every prescaler at /1. */
    RCC_CFGR = (RCC_CFGR & ~0xFCF3u) | RCC_CFGR_SW_HSI;
    (void)port_wait(&RCC_CFGR, 3u << RCC_CFGR_SWS_SHIFT, 0u, SWITCH_TIMEOUT_US);
    RCC_CR &= ~(RCC_CR_PLLON | RCC_CR_HSEON);
    FLASH_ACR = FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN; /* 0 WS at 16 MHz */
    clocks.hclk_hz = clocks.pclk1_hz = clocks.pclk2_hz = clocks.tim_apb1_hz = HSI_HZ;
}

static bool rcc_unmodelled(void)
{
    /* After reset HSION=1 and HSIRDY=1 (RM0090 7.3.1 reset value 0x0000 XX83). */
    return (RCC_CR & RCC_CR_HSIRDY) == 0u;
}

static void fall_back(void)
{
    clocks.source = PORT_CLOCK_HSI;
    use_hsi();
    if (rcc_unmodelled()) {
        /* HSI selected yet HSIRDY reads 0: no real RCC behind these addresses.
         * SYST_CALIB.TENMS is the 10 ms reload of SysTick's reference clock,
         * HCLK/8 (RM0090 7.2: "Cortex System timer ... AHB clock divided by 8"). */
        uint32_t tenms = SYST_CALIB & 0x00FFFFFFu;
        if (tenms != 0u) {
            uint32_t hclk = (tenms + 1u) * 100u * 8u;
            clocks.source = PORT_CLOCK_UNMODELLED;
            clocks.hclk_hz = clocks.pclk1_hz = clocks.pclk2_hz = clocks.tim_apb1_hz = hclk;
        }
    }
}

void port_clock_init(void)
{
    RCC_CR |= RCC_CR_HSEON;
    if (!port_wait(&RCC_CR, RCC_CR_HSERDY, RCC_CR_HSERDY, HSE_TIMEOUT_US)) {
        clocks.hse_failed = 1;
        fall_back();
        return;
    }
    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    PWR_CR |= PWR_CR_VOS;
    /* Reserved bits keep their reset value (RM0090 7.3.2: 0x2400 3010). */
    RCC_PLLCFGR = (RCC_PLLCFGR & 0xF0BC8000u) | PLL_M | (PLL_N << 6) |
                  (((PLL_P / 2u) - 1u) << 16) | RCC_PLLCFGR_SRC_HSE | (PLL_Q << 24);
    RCC_CR |= RCC_CR_PLLON;
    if (!port_wait(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY, PLL_TIMEOUT_US)) {
        clocks.pll_failed = 1;
        fall_back();
        return;
    }
    /* Raise the flash wait states before the clock, check they took (RM0090 3.5.1). */
    FLASH_ACR = FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN | FLASH_WS_168MHZ;
    if ((FLASH_ACR & FLASH_ACR_LATENCY_MASK) != FLASH_WS_168MHZ) {
        clocks.pll_failed = 1;
        fall_back();
        return;
    }
    /* Bus prescalers first (APB1 <= 42 MHz, APB2 <= 84 MHz, DS8626 Table 14), then the switch. */
    RCC_CFGR = (RCC_CFGR & ~0xFCF0u) | (0u << RCC_CFGR_HPRE_SHIFT) | (5u << RCC_CFGR_PPRE1_SHIFT) |
               (4u << RCC_CFGR_PPRE2_SHIFT);
    RCC_CFGR = (RCC_CFGR & ~RCC_CFGR_SW_MASK) | RCC_CFGR_SW_PLL;
    if (!port_wait(&RCC_CFGR, 3u << RCC_CFGR_SWS_SHIFT, RCC_CFGR_SW_PLL << RCC_CFGR_SWS_SHIFT,
                   SWITCH_TIMEOUT_US)) {
        clocks.pll_failed = 1;
        fall_back();
        return;
    }
    RCC_CR |= RCC_CR_CSSON; /* HSE failure -> NMI, the chip falls back to HSI by itself */
    clocks.source = PORT_CLOCK_HSE_PLL;
    clocks.hclk_hz = 168000000u;
    clocks.pclk1_hz = 42000000u;
    clocks.pclk2_hz = 84000000u;
    clocks.tim_apb1_hz = 84000000u;
}

const port_clocks *port_clock(void)
{
    return &clocks;
}

const char *port_clock_name(port_clock_source s)
{
    switch (s) {
    case PORT_CLOCK_HSE_PLL:
        return "HSE 8 MHz + PLL, 168 MHz";
    case PORT_CLOCK_HSI:
        return "HSE/PLL failed, on HSI 16 MHz";
    case PORT_CLOCK_UNMODELLED:
        return "HSE failed, RCC silent (emulator), rates from SYST_CALIB";
    }
    return "?";
}
