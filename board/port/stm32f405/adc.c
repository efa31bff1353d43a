/*
 * Battery voltage and current on ADC1 (RM0090 13), injected group of two
 * channels scanned by software trigger: JSQ3 = IN10 (BATT_V), JSQ4 = IN11
 * (BATT_I) with JL = 1 (13.13.12: two conversions run JSQ3 then JSQ4, their
 * results land in JDR1 and JDR2). No DMA and no interrupt: each read latches
 * the finished pair and starts the next scan, so a value is at most one call
 * old and a read never waits.
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#define ADC_VREF_MV 3300u     /* VREF+ tied to VDDA = 3.3 V on this board */
#define ADC_FULL_SCALE 4095u  /* 12 bits */
#define ADC_SMP_480 7u        /* SMPx = 111: 480 cycles, for the 10k divider (13.13.4) */
#define ADC_MAX_HZ 36000000u  /* DS8626 Table 66: fADC <= 36 MHz */

static uint16_t last_raw[HAL_ADC_COUNT];

uint16_t hal_adc_read_mv(hal_adc_ch ch)
{
    if ((unsigned)ch >= HAL_ADC_COUNT) {
        return 0;
    }
    if ((ADC1_SR & ADC_SR_JEOC) != 0u) {
        last_raw[HAL_ADC_BATTERY_V] = (uint16_t)(ADC1_JDR(1) & 0xFFFu);
        last_raw[HAL_ADC_BATTERY_I] = (uint16_t)(ADC1_JDR(2) & 0xFFFu);
        ADC1_SR = ~ADC_SR_JEOC; /* rc_w0 */
        ADC1_CR2 |= ADC_CR2_JSWSTART;
    }
    return (uint16_t)((uint32_t)last_raw[ch] * ADC_VREF_MV / ADC_FULL_SCALE);
}

void port_adc_init(void)
{
    RCC_APB2ENR |= RCC_APB2ENR_ADC1EN;
    (void)RCC_APB2ENR;
    uint32_t pclk2 = port_clock()->pclk2_hz;
    uint32_t pre = 0; /* ADCPRE: /2, /4, /6, /8 */
    while (pre < 3u && pclk2 / (2u * (pre + 1u)) > ADC_MAX_HZ) {
        pre++;
    }
    ADC_CCR = (ADC_CCR & ~(3u << 16)) | (pre << 16);
    uint32_t chv = PIN_BATT_V_ADC_CH;
    uint32_t chi = PIN_BATT_I_ADC_CH;
    _Static_assert(PIN_BATT_V_ADC_CH >= 10u && PIN_BATT_I_ADC_CH >= 10u, "SMPR1 holds channels 10-18");
    ADC1_SMPR1 |= (ADC_SMP_480 << (3u * (chv - 10u))) | (ADC_SMP_480 << (3u * (chi - 10u)));
    ADC1_JSQR = (1u << 20) | (chv << 10) | (chi << 15); /* JL=1, JSQ3, JSQ4 */
    ADC1_CR1 = ADC_CR1_SCAN;
    ADC1_CR2 = ADC_CR2_ADON;
    hal_delay_us(3); /* tSTAB, DS8626 Table 66: 3 us max */
    ADC1_CR2 |= ADC_CR2_JSWSTART;
}
