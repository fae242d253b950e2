/*
 * MCP4725 12-bit DAC over the TWI, interrupt driven.  One "fast mode" write per sample:
 * START, SLA+W, [0 0 PD1 PD0 D11..D8], [D7..D0], STOP = 29 SCL clocks, ~75 us at 400 kHz,
 * carried by the TWI ISR so the sample ISR only starts it.
 */
#ifndef PENDUBOT_MCP4725_H
#define PENDUBOT_MCP4725_H

#include <avr/io.h>
#include <stdint.h>

#include "board.h"

extern volatile uint8_t mcp4725_busy;     /* a transfer is in flight */
extern volatile uint8_t mcp4725_failed;   /* the last transfer ended in NACK / bus error */
extern volatile uint8_t mcp4725_tx[2];

void mcp4725_init(void);
/* Blocking write with polling (start-up, before interrupts are enabled); sets
 * mcp4725_failed like an interrupt-driven write. */
uint8_t mcp4725_write_blocking(uint16_t code);

/* Stop the transfer in flight (a hung bus) and restart the TWI; counts as failed. */
void mcp4725_abort(void);

/* Start a write from an ISR or with interrupts enabled; returns 0 if the bus is busy. */
static inline __attribute__((always_inline)) uint8_t mcp4725_start(uint16_t code)
{
    if (mcp4725_busy) return 0;
    mcp4725_busy = 1;
    mcp4725_failed = 0;
    mcp4725_tx[0] = (uint8_t)((code >> 8) & 0x0Fu);  /* fast mode, PD1:PD0 = 00 (normal) */
    mcp4725_tx[1] = (uint8_t)code;
    TWCR = (1u << TWINT) | (1u << TWSTA) | (1u << TWEN) | (1u << TWIE);
    return 1;
}

#endif
