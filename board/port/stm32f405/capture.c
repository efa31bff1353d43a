/*
 * Input capture on the two 32-bit timers (RM0090 18.3.5), free-running at
 * 1 MHz: TIM5 CH1/CH2 = RPM0/RPM1 (rising), TIM2 CH1 = sonar pulse width
 * (both edges), TIM2 CH2 = PPM (rising). The ISR turns a capture into board
 * time: t = hal_time_us() - (CNT - CCR), so the ISR's own latency drops out,
 * and queues it. Nothing else happens here.
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#define CAPTURE_TICK_HZ 1000000u
#define CAPTURE_FILTER 3u /* ICxF = 0011: fCK_INT, N=8 (18.4.7): ignores < 0.1 us glitches */

typedef struct {
    uint32_t base;
    uint8_t ch;
    uint8_t both;   /* both edges (CCxP = CCxNP = 1, 18.4.9) */
    uint8_t port;   /* pad, to tell the edge direction in both-edge mode */
    uint8_t pin;
    hal_edges_id id;
} capture_ch;

_Static_assert(PIN_RPM0_TIM == 5u && PIN_RPM1_TIM == 5u && PIN_SONAR_PW_TIM == 2u && PIN_PPM_TIM == 2u,
               "capture.c: RPM on TIM5, sonar/PPM on TIM2 (pin map)");

static const capture_ch chans[] = {
    {TIM5_BASE, PIN_RPM0_CH, 0, PIN_RPM0_PORT, PIN_RPM0_PIN, HAL_EDGES_RPM0},
    {TIM5_BASE, PIN_RPM1_CH, 0, PIN_RPM1_PORT, PIN_RPM1_PIN, HAL_EDGES_RPM1},
    {TIM2_BASE, PIN_SONAR_PW_CH, 1, PIN_SONAR_PW_PORT, PIN_SONAR_PW_PIN, HAL_EDGES_SONAR_PW},
    {TIM2_BASE, PIN_PPM_CH, 0, PIN_PPM_PORT, PIN_PPM_PIN, HAL_EDGES_PPM},
};

static void capture_isr(uint32_t base)
{
    uint32_t sr = TIM_SR(base);
    for (size_t i = 0; i < sizeof chans / sizeof chans[0]; i++) {
        const capture_ch *c = &chans[i];
        if (c->base != base || (sr & TIM_SR_CCIF(c->ch)) == 0u) {
            continue;
        }
        uint32_t ccr = TIM_CCR(base, c->ch); /* reading CCR clears CCxIF */
        uint32_t cnt = TIM_CNT(base);
        uint32_t now = hal_time_us();
        uint8_t rising = 1u;
        if (c->both) {
            rising = (uint8_t)((GPIO_IDR(c->port) >> c->pin) & 1u);
        }
        if ((sr & TIM_SR_CCOF(c->ch)) != 0u) {
            TIM_SR(base) = ~TIM_SR_CCOF(c->ch); /* rc_w0 */
            port_edge_lost(c->id); /* an edge came before the last was read */
        }
        port_edge_push(c->id, now - (cnt - ccr), rising);
    }
}

void TIM2_IRQHandler(void) { capture_isr(TIM2_BASE); }
void TIM5_IRQHandler(void) { capture_isr(TIM5_BASE); }

static void timer_init(uint32_t base)
{
    TIM_CR1(base) = 0u;
    TIM_PSC(base) = port_clock()->tim_apb1_hz / CAPTURE_TICK_HZ - 1u;
    TIM_ARR(base) = 0xFFFFFFFFu;
    uint32_t ccmr1 = 0u;
    uint32_t ccer = 0u;
    uint32_t dier = 0u;
    for (size_t i = 0; i < sizeof chans / sizeof chans[0]; i++) {
        const capture_ch *c = &chans[i];
        if (c->base != base) {
            continue;
        }
        uint32_t half = (TIM_CCMR_CC_IN_TI | TIM_CCMR_IC_FILTER(CAPTURE_FILTER)) << (8u * ((c->ch - 1u) % 2u));
        if (c->ch <= 2u) {
            ccmr1 |= half;
        } else {
            TIM_CCMR2(base) |= half;
        }
        ccer |= TIM_CCER_CCE(c->ch) | (c->both ? (TIM_CCER_CCP(c->ch) | TIM_CCER_CCNP(c->ch)) : 0u);
        dier |= TIM_DIER_CCIE(c->ch);
    }
    TIM_CCMR1(base) = ccmr1;
    TIM_CCER(base) = ccer;
    TIM_EGR(base) = TIM_EGR_UG;
    TIM_SR(base) = 0u;
    TIM_DIER(base) = dier;
    TIM_CR1(base) = TIM_CR1_CEN;
}

void port_capture_init(void)
{
    RCC_APB1ENR |= RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM5EN;
    (void)RCC_APB1ENR;
    timer_init(TIM2_BASE);
    timer_init(TIM5_BASE);
    port_irq_enable(IRQ_TIM2, PORT_PRIO_EDGES);
    port_irq_enable(IRQ_TIM5, PORT_PRIO_EDGES);
}
