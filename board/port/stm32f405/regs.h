/*
 * Minimal STM32F405 register definitions, written from the reference manual
 * RM0090 Rev 19 ("RM0090") and the Cortex-M4 programming manual PM0214 Rev 10
 * ("PM0214"). Only the registers and bits this port uses. Included by the
 * port's .c files only: the portable core never sees it.
 *
 * Base addresses: RM0090 2.3, Table 1 "STM32F4xx register boundary
 * addresses" (p. 64-67). Each block below cites its register map.
 */
#ifndef STM32F405_REGS_H
#define STM32F405_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* ---- Cortex-M4 system control (PM0214 4.3-4.5) ----------------------- */
#define SCB_ICSR REG32(0xE000ED04u)  /* PM0214 4.4.3 */
#define SCB_ICSR_PENDSTSET (1u << 26)
#define SCB_VTOR REG32(0xE000ED08u)  /* PM0214 4.4.4 */
#define SCB_AIRCR REG32(0xE000ED0Cu) /* PM0214 4.4.5 */
#define SCB_AIRCR_VECTKEY (0x05FAu << 16)
#define SCB_AIRCR_SYSRESETREQ (1u << 2)
#define SCB_SHPR3 REG32(0xE000ED20u) /* PM0214 4.4.8: PRI_15 SysTick in [31:24] */
#define SCB_CPACR REG32(0xE000ED88u) /* PM0214 4.6.1: CP10/CP11 full access = 0xF << 20 */
#define SCB_CFSR REG32(0xE000ED28u)  /* PM0214 4.4.11 */

#define SYST_CSR REG32(0xE000E010u)   /* PM0214 4.5.1 */
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2) /* 1 = processor clock (HCLK) */
#define SYST_RVR REG32(0xE000E014u)   /* PM0214 4.5.2, 24 bits */
#define SYST_CVR REG32(0xE000E018u)   /* PM0214 4.5.3 */
#define SYST_CALIB REG32(0xE000E01Cu) /* PM0214 4.5.4: TENMS in [23:0] */

#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n)) /* PM0214 4.2.2 */
#define NVIC_ICER(n) REG32(0xE000E180u + 4u * (n)) /* PM0214 4.2.3 */
#define NVIC_IPR8(irq) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (irq))) /* 4.2.7 */
#define NVIC_PRIO_BITS 4u /* RM0090 10.1.1: 16 programmable priority levels */

/* ---- IRQ numbers: RM0090 10.1.3, Table 61 (p. 372-375) ------------------- */
enum {
    IRQ_EXTI4 = 10,
    IRQ_ADC = 18,
    IRQ_CAN1_TX = 19,
    IRQ_CAN1_RX0 = 20,
    IRQ_CAN1_SCE = 22,
    IRQ_EXTI9_5 = 23,
    IRQ_TIM2 = 28,
    IRQ_TIM3 = 29,
    IRQ_TIM4 = 30,
    IRQ_SPI1 = 35,
    IRQ_USART1 = 37,
    IRQ_USART2 = 38,
    IRQ_USART3 = 39,
    IRQ_EXTI15_10 = 40,
    IRQ_TIM5 = 50,
    IRQ_UART4 = 52,
    IRQ_UART5 = 53,
    IRQ_USART6 = 71,
    IRQ_COUNT = 82, /* 16 + 82 vectors = 0x188 bytes (protocol/IMAGE.md) */
};

/* ---- RCC: RM0090 7.3, register map 7.3.25 (p. 265) ------------------------ */
#define RCC_BASE 0x40023800u
#define RCC_CR REG32(RCC_BASE + 0x00u)
#define RCC_CR_HSION (1u << 0)
#define RCC_CR_HSIRDY (1u << 1)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)
#define RCC_CR_CSSON (1u << 19)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR REG32(RCC_BASE + 0x04u) /* 7.3.2: M[5:0] N[14:6] P[17:16] SRC[22] Q[27:24] */
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CFGR REG32(RCC_BASE + 0x08u) /* 7.3.3 */
#define RCC_CFGR_SW_MASK 0x3u
#define RCC_CFGR_SW_HSI 0x0u
#define RCC_CFGR_SW_PLL 0x2u
#define RCC_CFGR_SWS_SHIFT 2u
#define RCC_CFGR_HPRE_SHIFT 4u  /* 0xxx: /1 */
#define RCC_CFGR_PPRE1_SHIFT 10u /* 100: /2, 101: /4 */
#define RCC_CFGR_PPRE2_SHIFT 13u
#define RCC_CIR REG32(RCC_BASE + 0x0Cu)
#define RCC_APB1RSTR REG32(RCC_BASE + 0x20u)
#define RCC_AHB1ENR REG32(RCC_BASE + 0x30u) /* 7.3.10: GPIOxEN = bit x */
#define RCC_APB1ENR REG32(RCC_BASE + 0x40u) /* 7.3.13 */
#define RCC_APB1ENR_TIM2EN (1u << 0)
#define RCC_APB1ENR_TIM3EN (1u << 1)
#define RCC_APB1ENR_TIM4EN (1u << 2)
#define RCC_APB1ENR_TIM5EN (1u << 3)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB1ENR_UART5EN (1u << 20)
#define RCC_APB1ENR_CAN1EN (1u << 25)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB2ENR REG32(RCC_BASE + 0x44u) /* 7.3.14 */
#define RCC_APB2ENR_USART1EN (1u << 4)
#define RCC_APB2ENR_USART6EN (1u << 5)
#define RCC_APB2ENR_ADC1EN (1u << 8)
#define RCC_APB2ENR_SPI1EN (1u << 12)
#define RCC_APB2ENR_SYSCFGEN (1u << 14)
#define RCC_CSR REG32(RCC_BASE + 0x74u) /* 7.3.21 */
#define RCC_CSR_LSION (1u << 0)
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_BORRSTF (1u << 25)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)
#define RCC_CSR_LPWRRSTF (1u << 31)

/* ---- Flash interface: RM0090 3.9, 3.9.1 FLASH_ACR (p. 98) ------------------ */
#define FLASH_ACR REG32(0x40023C00u)
#define FLASH_ACR_LATENCY_MASK 0x7u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* ---- PWR: RM0090 5.4.1 PWR_CR (p. 145) ---------------------------------------- */
#define PWR_CR REG32(0x40007000u)
#define PWR_CR_VOS (1u << 14) /* 1 = scale 1 mode, needed for 168 MHz */

/* ---- GPIO: RM0090 8.4, register map 8.4.11 (p. 287) ---------------------------- */
#define GPIO_BASE(port) (0x40020000u + 0x400u * (uint32_t)(port))
#define GPIO_MODER(p) REG32(GPIO_BASE(p) + 0x00u)
#define GPIO_OTYPER(p) REG32(GPIO_BASE(p) + 0x04u)
#define GPIO_OSPEEDR(p) REG32(GPIO_BASE(p) + 0x08u)
#define GPIO_PUPDR(p) REG32(GPIO_BASE(p) + 0x0Cu)
#define GPIO_IDR(p) REG32(GPIO_BASE(p) + 0x10u)
#define GPIO_ODR(p) REG32(GPIO_BASE(p) + 0x14u)
#define GPIO_BSRR(p) REG32(GPIO_BASE(p) + 0x18u)
#define GPIO_AFRL(p) REG32(GPIO_BASE(p) + 0x20u)
#define GPIO_AFRH(p) REG32(GPIO_BASE(p) + 0x24u)
#define GPIO_MODE_INPUT 0u /* 8.4.1 */
#define GPIO_MODE_OUTPUT 1u
#define GPIO_MODE_AF 2u
#define GPIO_MODE_ANALOG 3u

/* ---- SYSCFG: RM0090 9.2, map 9.2.8 (p. 294) ------------------------------------- */
#define SYSCFG_MEMRMP REG32(0x40013800u)             /* 9.2.1: MEM_MODE 01 = system flash at 0 */
#define SYSCFG_EXTICR(n) REG32(0x40013808u + 4u * (n)) /* 9.2.3-9.2.6 */

/* ---- EXTI: RM0090 12.3, map 12.3.7 (p. 385) --------------------------------------- */
#define EXTI_IMR REG32(0x40013C00u)
#define EXTI_RTSR REG32(0x40013C08u)
#define EXTI_FTSR REG32(0x40013C0Cu)
#define EXTI_PR REG32(0x40013C14u)

/* ---- USART: RM0090 30.6, map 30.6.8 (p. 1010) --------------------------------------- */
#define USART1_BASE 0x40011000u
#define USART2_BASE 0x40004400u
#define UART5_BASE 0x40005000u
#define USART6_BASE 0x40011400u
#define USART_SR(b) REG32((b) + 0x00u)
#define USART_DR(b) REG32((b) + 0x04u)
#define USART_BRR(b) REG32((b) + 0x08u)
#define USART_CR1(b) REG32((b) + 0x0Cu)
#define USART_CR2(b) REG32((b) + 0x10u)
#define USART_CR3(b) REG32((b) + 0x14u)
#define USART_SR_PE (1u << 0)
#define USART_SR_FE (1u << 1)
#define USART_SR_NF (1u << 2)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TC (1u << 6)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_PS (1u << 9)
#define USART_CR1_PCE (1u << 10)
#define USART_CR1_M (1u << 12)
#define USART_CR1_UE (1u << 13)
#define USART_CR2_STOP_2 (2u << 12)

/* ---- SPI: RM0090 28.5, map 28.5.10 (p. 927) ------------------------------------------ */
#define SPI1_BASE 0x40013000u
#define SPI_CR1(b) REG32((b) + 0x00u)
#define SPI_SR(b) REG32((b) + 0x08u)
#define SPI_DR(b) REG32((b) + 0x0Cu)
#define SPI_CR1_CPHA (1u << 0)
#define SPI_CR1_CPOL (1u << 1)
#define SPI_CR1_MSTR (1u << 2)
#define SPI_CR1_BR_SHIFT 3u
#define SPI_CR1_SPE (1u << 6)
#define SPI_CR1_SSI (1u << 8)
#define SPI_CR1_SSM (1u << 9)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)

/* ---- General-purpose timers TIM2-5: RM0090 18.4, map 18.4.21 (p. 640) ------------------ */
#define TIM2_BASE 0x40000000u
#define TIM3_BASE 0x40000400u
#define TIM4_BASE 0x40000800u
#define TIM5_BASE 0x40000C00u
#define TIM_CR1(b) REG32((b) + 0x00u)
#define TIM_DIER(b) REG32((b) + 0x0Cu)
#define TIM_SR(b) REG32((b) + 0x10u)
#define TIM_EGR(b) REG32((b) + 0x14u)
#define TIM_CCMR1(b) REG32((b) + 0x18u)
#define TIM_CCMR2(b) REG32((b) + 0x1Cu)
#define TIM_CCER(b) REG32((b) + 0x20u)
#define TIM_CNT(b) REG32((b) + 0x24u)
#define TIM_PSC(b) REG32((b) + 0x28u)
#define TIM_ARR(b) REG32((b) + 0x2Cu)
#define TIM_CCR(b, ch) REG32((b) + 0x34u + 4u * ((uint32_t)(ch) - 1u)) /* ch 1..4 */
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_EGR_UG (1u << 0)
#define TIM_SR_CCIF(ch) (1u << (ch))        /* CC1IF = bit 1 */
#define TIM_SR_CCOF(ch) (1u << ((ch) + 8u)) /* CC1OF = bit 9 */
#define TIM_DIER_CCIE(ch) (1u << (ch))
#define TIM_CCMR_OC_PWM1 (6u << 4) /* OCxM = 110 (18.4.7), per 8-bit half */
#define TIM_CCMR_OCPE (1u << 3)
#define TIM_CCMR_CC_IN_TI (1u << 0) /* CCxS = 01: ICx mapped on TIx */
#define TIM_CCMR_IC_FILTER(n) ((uint32_t)(n) << 4)
#define TIM_CCER_CCE(ch) (1u << (4u * ((ch) - 1u)))
#define TIM_CCER_CCP(ch) (1u << (4u * ((ch) - 1u) + 1u))
#define TIM_CCER_CCNP(ch) (1u << (4u * ((ch) - 1u) + 3u))

/* ---- ADC1: RM0090 13.13, map 13.13.18 (p. 427) ------------------------------------------ */
#define ADC1_BASE 0x40012000u
#define ADC1_SR REG32(ADC1_BASE + 0x00u)
#define ADC1_CR1 REG32(ADC1_BASE + 0x04u)
#define ADC1_CR2 REG32(ADC1_BASE + 0x08u)
#define ADC1_SMPR1 REG32(ADC1_BASE + 0x0Cu) /* channels 10-18, 3 bits each */
#define ADC1_JSQR REG32(ADC1_BASE + 0x38u)
#define ADC1_JDR(n) REG32(ADC1_BASE + 0x3Cu + 4u * ((n) - 1u)) /* n 1..4 */
#define ADC_CCR REG32(0x40012300u + 0x04u) /* 13.13.16: ADCPRE[17:16] */
#define ADC_SR_JEOC (1u << 2)
#define ADC_CR1_SCAN (1u << 8)
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_JSWSTART (1u << 22)

/* ---- IWDG: RM0090 21.4, map 21.4.5 (p. 698) ---------------------------------------------- */
#define IWDG_KR REG32(0x40003000u)
#define IWDG_PR REG32(0x40003004u)
#define IWDG_RLR REG32(0x40003008u)
#define IWDG_SR REG32(0x4000300Cu)
#define IWDG_KEY_UNLOCK 0x5555u
#define IWDG_KEY_RELOAD 0xAAAAu
#define IWDG_KEY_START 0xCCCCu
#define IWDG_LSI_HZ 32000u /* RM0090 21.3.1: LSI nominal 32 kHz (17-47 kHz, DS8626 Table 40) */

/* ---- bxCAN CAN1: RM0090 32.9, map 32.9.5 (p. 1102) ---------------------------------------- */
#define CAN1_BASE 0x40006400u
#define CAN_MCR REG32(CAN1_BASE + 0x000u)
#define CAN_MSR REG32(CAN1_BASE + 0x004u)
#define CAN_TSR REG32(CAN1_BASE + 0x008u)
#define CAN_RF0R REG32(CAN1_BASE + 0x00Cu)
#define CAN_IER REG32(CAN1_BASE + 0x014u)
#define CAN_ESR REG32(CAN1_BASE + 0x018u)
#define CAN_BTR REG32(CAN1_BASE + 0x01Cu)
#define CAN_TIR(m) REG32(CAN1_BASE + 0x180u + 0x10u * (m))
#define CAN_TDTR(m) REG32(CAN1_BASE + 0x184u + 0x10u * (m))
#define CAN_TDLR(m) REG32(CAN1_BASE + 0x188u + 0x10u * (m))
#define CAN_TDHR(m) REG32(CAN1_BASE + 0x18Cu + 0x10u * (m))
#define CAN_RI0R REG32(CAN1_BASE + 0x1B0u)
#define CAN_RDT0R REG32(CAN1_BASE + 0x1B4u)
#define CAN_RDL0R REG32(CAN1_BASE + 0x1B8u)
#define CAN_RDH0R REG32(CAN1_BASE + 0x1BCu)
#define CAN_FMR REG32(CAN1_BASE + 0x200u)
#define CAN_FM1R REG32(CAN1_BASE + 0x204u)
#define CAN_FS1R REG32(CAN1_BASE + 0x20Cu)
#define CAN_FFA1R REG32(CAN1_BASE + 0x214u)
#define CAN_FA1R REG32(CAN1_BASE + 0x21Cu)
#define CAN_F0R1 REG32(CAN1_BASE + 0x240u)
#define CAN_F0R2 REG32(CAN1_BASE + 0x244u)
#define CAN_MCR_INRQ (1u << 0)
#define CAN_MCR_SLEEP (1u << 1)
#define CAN_MCR_TXFP (1u << 2) /* transmit in request order: keeps a segmented stream in order */
#define CAN_MCR_ABOM (1u << 6)
#define CAN_MSR_INAK (1u << 0)
#define CAN_MSR_SLAK (1u << 1)
#define CAN_TSR_TME0 (1u << 26)
#define CAN_RF0R_FMP0_MASK 0x3u
#define CAN_RF0R_FOVR0 (1u << 4)
#define CAN_RF0R_RFOM0 (1u << 5)
#define CAN_IER_FMPIE0 (1u << 1)
#define CAN_TIR_TXRQ (1u << 0)
#define CAN_TIR_IDE (1u << 2)
#define CAN_FMR_FINIT (1u << 0)

/* ---- identity: RM0090 39.1 unique device ID (p. 1712), 39.2 flash size (p. 1713) ------- */
#define UID_BASE 0x1FFF7A10u
#define SYSTEM_MEMORY_BASE 0x1FFF0000u /* RM0090 2.4 / AN2606: ROM bootloader, MSP then reset vector */

#endif /* STM32F405_REGS_H */
