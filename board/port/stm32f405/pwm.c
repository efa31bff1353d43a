/*
 * PWM outputs: group 0 (outputs 0-3) on TIM3 CH1-4, group 1 (4-7) on TIM4
 * CH1-4 (pin map), 1 MHz tick so a compare value is a pulse width in us.
 * PWM mode 1 with preload (RM0090 18.3.9): a new width takes effect at the
 * next update, never mid-pulse. Until the core writes a width, CCR is 0 and
 * the pin stays low (no pulse at all).
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#define PWM_TICK_HZ 1000000u
#define PWM_RATE_MIN_HZ 16u   /* ARR is 16 bits at 1 MHz: 65536 us frame */
#define PWM_RATE_MAX_HZ 2000u /* leaves 500 us frames, the shortest our ESCs take */
#define PWM_RATE_DEFAULT_HZ 50u

_Static_assert(PORT_PWM_GROUP0_TIM == 3u && PORT_PWM_GROUP1_TIM == 4u,
               "pwm.c drives TIM3 and TIM4: update it with the pin map");

static const uint8_t map[CFG_PWM_CHANNELS][2] = PORT_PWM_MAP;

static uint32_t tim_base(uint32_t tim)
{
    return tim == 3u ? TIM3_BASE : TIM4_BASE;
}

int hal_pwm_set_rate(uint8_t group, uint16_t rate_hz)
{
    if (group >= CFG_PWM_GROUPS || rate_hz < PWM_RATE_MIN_HZ || rate_hz > PWM_RATE_MAX_HZ) {
        return HAL_ERR_ARG;
    }
    uint32_t b = group == 0u ? TIM3_BASE : TIM4_BASE;
    TIM_ARR(b) = PWM_TICK_HZ / rate_hz - 1u; /* preloaded (ARPE): applies at the next update */
    return HAL_OK;
}

void hal_pwm_write(uint8_t channel, uint16_t pulse_us)
{
    if (channel >= CFG_PWM_CHANNELS) {
        return;
    }
    TIM_CCR(tim_base(map[channel][0]), map[channel][1]) = pulse_us;
}

uint16_t hal_pwm_read(uint8_t channel)
{
    if (channel >= CFG_PWM_CHANNELS) {
        return 0;
    }
    return (uint16_t)TIM_CCR(tim_base(map[channel][0]), map[channel][1]);
}

static void timer_init(uint32_t b)
{
    TIM_CR1(b) = 0u;
    TIM_PSC(b) = port_clock()->tim_apb1_hz / PWM_TICK_HZ - 1u;
    TIM_ARR(b) = PWM_TICK_HZ / PWM_RATE_DEFAULT_HZ - 1u;
    for (uint32_t ch = 1u; ch <= 4u; ch++) {
        TIM_CCR(b, ch) = 0u;
    }
    uint32_t oc = TIM_CCMR_OC_PWM1 | TIM_CCMR_OCPE;
    TIM_CCMR1(b) = oc | (oc << 8);
    TIM_CCMR2(b) = oc | (oc << 8);
    TIM_CCER(b) = TIM_CCER_CCE(1) | TIM_CCER_CCE(2) | TIM_CCER_CCE(3) | TIM_CCER_CCE(4);
    TIM_EGR(b) = TIM_EGR_UG; /* load PSC and the preloads now */
    TIM_CR1(b) = TIM_CR1_ARPE | TIM_CR1_CEN;
}

void port_pwm_init(void)
{
    RCC_APB1ENR |= RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN;
    (void)RCC_APB1ENR;
    timer_init(TIM3_BASE);
    timer_init(TIM4_BASE);
}
