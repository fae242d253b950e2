#include "hctl2032.h"

#include <util/delay.h>

void hctl_init(void)
{
    HCTL_DATA_DDR = 0x00;  /* bus: inputs, no pull-ups */
    PORTA = 0x00;
    /* /OE high, SEL1=1 SEL2=0, X, EN1=1 EN2=0 (4x), resets released */
    HCTL_CTRL_PORT = (1u << HCTL_OE) | (1u << HCTL_SEL1) | (1u << HCTL_EN1)
                   | (1u << HCTL_RSTX) | (1u << HCTL_RSTY);
    HCTL_CTRL_DDR = 0xFF;
    /* Timer2 CTC, toggle OC2A on match, OCR2A = 0, no prescaler: 16 MHz / 2 = 8 MHz */
    DDRB |= (1u << PB4);
    OCR2A = 0;
    TCCR2A = (1u << COM2A0) | (1u << WGM21);
    TCCR2B = (1u << CS20);
    hctl_reset();
}

void hctl_reset(void)
{
    HCTL_CTRL_PORT &= (uint8_t)~((1u << HCTL_RSTX) | (1u << HCTL_RSTY));
    _delay_us(1);  /* >= 1 clock of the 8 MHz decoder clock */
    HCTL_CTRL_PORT |= (1u << HCTL_RSTX) | (1u << HCTL_RSTY);
}
