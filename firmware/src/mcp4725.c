#include "mcp4725.h"

#include <avr/interrupt.h>
#include <util/atomic.h>
#include <util/twi.h>

volatile uint8_t mcp4725_busy;
volatile uint8_t mcp4725_failed;
volatile uint8_t mcp4725_tx[2];
static volatile uint8_t idx;

void mcp4725_init(void)
{
    PORTD |= (1u << PD0) | (1u << PD1);  /* weak pull-ups; the shield has 4k7 on SDA/SCL */
    TWSR = 0;                            /* prescaler 1 */
    TWBR = TWI_TWBR;
    TWCR = (1u << TWEN);
}

static uint8_t wait_twint(void)
{
    uint16_t n = 0;
    while (!(TWCR & (1u << TWINT)))
        if (++n == 0) return 0;  /* ~ 65536 polls: bus stuck */
    return 1;
}

uint8_t mcp4725_write_blocking(uint16_t code)
{
    uint8_t ok = 0;
    TWCR = (1u << TWINT) | (1u << TWSTA) | (1u << TWEN);
    if (!wait_twint() || (TW_STATUS != TW_START)) goto out;
    TWDR = (uint8_t)(MCP4725_ADDR << 1);
    TWCR = (1u << TWINT) | (1u << TWEN);
    if (!wait_twint() || TW_STATUS != TW_MT_SLA_ACK) goto out;
    TWDR = (uint8_t)((code >> 8) & 0x0Fu);
    TWCR = (1u << TWINT) | (1u << TWEN);
    if (!wait_twint() || TW_STATUS != TW_MT_DATA_ACK) goto out;
    TWDR = (uint8_t)code;
    TWCR = (1u << TWINT) | (1u << TWEN);
    if (!wait_twint() || TW_STATUS != TW_MT_DATA_ACK) goto out;
    ok = 1;
out:
    TWCR = (1u << TWINT) | (1u << TWSTO) | (1u << TWEN);
    mcp4725_failed = !ok;
    return ok;
}

void mcp4725_abort(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        TWCR = 0;               /* TWEN off ends any transfer and releases SDA/SCL */
        TWCR = (1u << TWEN);
        mcp4725_busy = 0;
        mcp4725_failed = 1;
    }
}

ISR(TWI_vect)
{
    switch (TW_STATUS) {
    case TW_START:
    case TW_REP_START:
        idx = 0;
        TWDR = (uint8_t)(MCP4725_ADDR << 1);
        TWCR = (1u << TWINT) | (1u << TWEN) | (1u << TWIE);
        return;
    case TW_MT_SLA_ACK:
    case TW_MT_DATA_ACK:
        if (idx < 2) {
            TWDR = mcp4725_tx[idx++];
            TWCR = (1u << TWINT) | (1u << TWEN) | (1u << TWIE);
            return;
        }
        break;  /* done */
    default:    /* NACK, arbitration lost, bus error */
        mcp4725_failed = 1;
        break;
    }
    TWCR = (1u << TWINT) | (1u << TWSTO) | (1u << TWEN);  /* STOP, interrupt off */
    mcp4725_busy = 0;
}
