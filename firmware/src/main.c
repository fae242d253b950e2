/*
 * Pendubot USB I/O module firmware (Arduino Mega 2560, bare metal, avr-libc): the AVR
 * side of hw.h and the two entry points of the logic in device.c.
 *
 * Timer1 compare-A interrupt at the sample rate (default 1 kHz, 1.25 kHz as seed 001):
 *   1. latch and read both HCTL-2032 counters (interrupts still off: fixed latency)
 *   2. sei(): from here on the USART RX and TWI interrupts may preempt
 *   3. read the supply ADC (conversion started one tick earlier), start the next one
 *   4. dev_tick(): supply monitor, command watchdog, DAC health, this tick's MCP4725
 *      write (the TWI interrupt finishes it), the snapshot for the main loop
 * Main loop: dev_loop_pass() forever.
 *
 * Safety (device.c): output forced to 0 V and the amplifier enable dropped when no COMMAND
 * arrives within the watchdog timeout, the 12 V supply sags, or the DAC fails to take
 * DAC_FAULT_TICKS writes in a row.  A hung main loop or a dead timer interrupt resets the
 * MCU through the AVR hardware watchdog (60 ms); FLAG_WDT_RESET then stays set in every
 * SAMPLE.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>

#include "board.h"
#include "device.h"
#include "hctl2032.h"
#include "hw.h"
#include "mcp4725.h"
#include "protocol.h"
#include "uart.h"

static uint8_t g_mcusr __attribute__((section(".noinit")));  /* .init3 runs before .bss is cleared */

/* Read and clear the reset cause before anything else, and stop a watchdog that is still
 * running after a watchdog reset (avr-libc recommendation). */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    g_mcusr = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

uint8_t hw_dac_status(void)
{
    if (mcp4725_busy) return HW_DAC_BUSY;
    return mcp4725_failed ? HW_DAC_FAILED : HW_DAC_DONE;
}

void hw_dac_start(uint16_t code) { (void)mcp4725_start(code); }  /* not busy: see hw.h */
void hw_dac_abort(void) { mcp4725_abort(); }

void hw_amp_enable(uint8_t on)
{
    if (on) AMP_EN_PORT |= (1u << AMP_EN_BIT);
    else AMP_EN_PORT &= (uint8_t)~(1u << AMP_EN_BIT);
}

void hw_led(uint8_t on)
{
    if (on) LED_PORT |= (1u << LED_BIT);
    else LED_PORT &= (uint8_t)~(1u << LED_BIT);
}

void hw_wdt_reset(void) { wdt_reset(); }

void hw_timer_set_rate(uint16_t rate_hz)
{
    HW_ATOMIC {
        TCCR1B = 0;
        TCCR1A = 0;
        TCNT1 = 0;
        OCR1A = (uint16_t)(TIMER1_HZ / rate_hz - 1u);
        TIFR1 = (1u << OCF1A);
        TIMSK1 = (1u << OCIE1A);
        TCCR1B = (1u << WGM12) | (1u << CS11);  /* CTC, clk/8 = 2 MHz */
    }
}

/* First supply reading (blocking), then the next conversion is left running. */
static uint16_t adc_init(void)
{
    uint16_t adc;
    ADMUX = (1u << REFS0) | SUPPLY_ADC_CHANNEL;                  /* AVcc reference */
    ADCSRB = 0;
    DIDR0 = (1u << SUPPLY_ADC_CHANNEL);
    ADCSRA = (1u << ADEN) | (1u << ADPS2) | (1u << ADPS1) | (1u << ADPS0);  /* 125 kHz */
    ADCSRA |= (1u << ADSC);
    while (ADCSRA & (1u << ADSC)) {}
    adc = ADC;
    ADCSRA |= (1u << ADSC);
    return adc;
}

ISR(TIMER1_COMPA_vect)
{
    int32_t c1 = hctl_read(0);
    int32_t c2 = hctl_read(1);
    uint16_t adc;
    sei();
    adc = ADC;
    ADCSRA |= (1u << ADSC);
    dev_tick(c1, c2, adc);
}

int main(void)
{
    uint8_t dac_ok;
    uint16_t adc;

    AMP_EN_DDR |= (1u << AMP_EN_BIT);
    hw_amp_enable(0);
    LED_DDR |= (1u << LED_BIT);

    mcp4725_init();
    dac_ok = mcp4725_write_blocking(PROTO_DAC_ZERO_CODE);  /* 0 V before anything else */
    hctl_init();
    uart_init();
    adc = adc_init();
    dev_init((g_mcusr & (1u << WDRF)) ? PROTO_FLAG_WDT_RESET : 0u, adc, dac_ok);
    wdt_enable(WDTO_60MS);
    sei();

    for (;;) dev_loop_pass();
}
