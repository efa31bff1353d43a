/*
 * SPI1 master for the IMU (RM0090 28.3.3 master mode, 28.5 registers), mode 3
 * (CPOL=1, CPHA=1; the ICM-42688-P samples on the rising edge, datasheet 9.6),
 * software chip select on IMU_CS. Polled, byte by byte, every wait bounded.
 */
#include "pins_gen.h"
#include "port.h"
#include "regs.h"

#define SPI_IMU_MAX_HZ 10500000u /* well under the ICM-42688-P's 24 MHz (datasheet Table 5) */
#define SPI_BYTE_TIMEOUT_US 50u  /* one byte at >= 328 kHz (the slowest divider) is 25 us */

static void cs(bool asserted)
{
    GPIO_BSRR(PIN_IMU_CS_PORT) = asserted ? (1u << (PIN_IMU_CS_PIN + 16u)) : (1u << PIN_IMU_CS_PIN);
}

static int imu_xfer(const hal_spi_dev *d, const uint8_t *tx, uint8_t *rx, size_t n)
{
    (void)d;
    if (n == 0u) {
        return HAL_OK;
    }
    int rc = HAL_OK;
    (void)SPI_DR(SPI1_BASE); /* drop a stale byte */
    cs(true);
    for (size_t i = 0; i < n; i++) {
        if (!port_wait(&SPI_SR(SPI1_BASE), SPI_SR_TXE, SPI_SR_TXE, SPI_BYTE_TIMEOUT_US)) {
            rc = HAL_ERR_TIMEOUT;
            break;
        }
        SPI_DR(SPI1_BASE) = tx != NULL ? tx[i] : 0u;
        if (!port_wait(&SPI_SR(SPI1_BASE), SPI_SR_RXNE, SPI_SR_RXNE, SPI_BYTE_TIMEOUT_US)) {
            rc = HAL_ERR_TIMEOUT;
            break;
        }
        uint8_t b = (uint8_t)SPI_DR(SPI1_BASE);
        if (rx != NULL) {
            rx[i] = b;
        }
    }
    (void)port_wait(&SPI_SR(SPI1_BASE), SPI_SR_BSY, 0u, SPI_BYTE_TIMEOUT_US);
    cs(false);
    return rc;
}

static const hal_spi_dev imu_dev = {imu_xfer, NULL};

const hal_spi_dev *hal_spi_imu(void)
{
    return &imu_dev;
}

void port_spi_init(void)
{
    RCC_APB2ENR |= RCC_APB2ENR_SPI1EN;
    (void)RCC_APB2ENR;
    uint32_t pclk = port_clock()->pclk2_hz;
    uint32_t br = 0; /* fPCLK / 2^(br+1) */
    while (br < 7u && (pclk >> (br + 1u)) > SPI_IMU_MAX_HZ) {
        br++;
    }
    SPI_CR1(SPI1_BASE) = 0u;
    SPI_CR1(SPI1_BASE) = SPI_CR1_CPHA | SPI_CR1_CPOL | SPI_CR1_MSTR | (br << SPI_CR1_BR_SHIFT) |
                         SPI_CR1_SSM | SPI_CR1_SSI;
    SPI_CR1(SPI1_BASE) |= SPI_CR1_SPE;
    cs(false);
}
