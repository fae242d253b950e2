/*
 * The hardware the device logic (device.c) drives.  The AVR build implements these in
 * main.c with registers and the MCP4725 driver; the host test (test/test_device.c)
 * implements them with fakes.  The UART side is uart.h (uart_getc, uart_write,
 * uart_rx_overruns), implemented the same two ways.
 */
#ifndef PENDUBOT_HW_H
#define PENDUBOT_HW_H

#include <stdint.h>

#ifdef __AVR__
#include <util/atomic.h>
#define HW_ATOMIC ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
#else
#define HW_ATOMIC  /* host test: one thread, nothing preempts */
#endif

/* outcome of the DAC write started on the previous tick */
#define HW_DAC_DONE   0u  /* acknowledged by the DAC: it holds that code */
#define HW_DAC_FAILED 1u  /* NACK, bus error, or aborted */
#define HW_DAC_BUSY   2u  /* still on the bus */

uint8_t hw_dac_status(void);
/* Start a write; only called when hw_dac_status() is not HW_DAC_BUSY. */
void    hw_dac_start(uint16_t code);
/* Give up the transfer in flight and reset the bus interface (status becomes FAILED). */
void    hw_dac_abort(void);
void    hw_amp_enable(uint8_t on);    /* the hardware cut-off of the output stage */
void    hw_led(uint8_t on);
void    hw_wdt_reset(void);           /* pet the MCU watchdog */
void    hw_timer_set_rate(uint16_t rate_hz);  /* sample timer, restarted from 0 */

#endif
