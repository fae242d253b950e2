/*
 * The firmware's logic without the hardware (docs/serial-protocol.md, "Firmware"):
 *   dev_tick()      the sample interrupt after the encoder latch: supply monitor, command
 *                   watchdog, DAC health, this tick's DAC write, the SAMPLE snapshot;
 *   dev_loop_pass() one pass of the main loop: pet the watchdog if a tick ran, parse at
 *                   most RX_BYTES_PER_PASS received bytes and act on the frames, give up a
 *                   stale partial frame, frame the snapshot as a SAMPLE, drive the LED.
 * The hardware is behind hw.h and uart.h.
 */
#ifndef PENDUBOT_DEVICE_H
#define PENDUBOT_DEVICE_H

#include <stdint.h>

/* sticky_flags: PROTO_FLAG_WDT_RESET after a watchdog reset; supply_adc: the first
 * supply reading; dac_ok: the start-up write of 0 V was acknowledged. */
void dev_init(uint8_t sticky_flags, uint16_t supply_adc, uint8_t dac_ok);
void dev_tick(int32_t count1, int32_t count2, uint16_t supply_adc);
void dev_loop_pass(void);

#endif
