/*
 * HCTL-2032 dual-axis quadrature decoder/counter on an 8-bit bus (32-bit counters).
 *
 * Byte select (HCTL-2022/2032 data sheet):  SEL1 SEL2 -> byte
 *                                              0    1  -> D4 (MSB)
 *                                              1    1  -> D3
 *                                              0    0  -> D2
 *                                              1    0  -> D1 (LSB)
 * Read: select the axis (X/Y), /OE low (latches the count: the inhibit logic keeps it
 * while the counter keeps counting), read MSB..LSB, /OE high (releases the inhibit).
 * Data are valid ~65 ns after a SEL change: two NOPs (125 ns) + the PIN synchroniser.
 * Everything is inline and loop-free so the sample ISR has a fixed, countable length.
 */
#ifndef PENDUBOT_HCTL2032_H
#define PENDUBOT_HCTL2032_H

#include <avr/io.h>
#include <stdint.h>

#include "board.h"

void hctl_init(void);      /* pins, 8 MHz clock on OC2A, 4x mode, counters reset */
void hctl_reset(void);     /* pulse /RSTX and /RSTY */

#define HCTL_SEL_MASK ((1u << HCTL_SEL1) | (1u << HCTL_SEL2))
#define HCTL_NOP2() __asm__ __volatile__("nop\n\tnop" ::: "memory")

static inline __attribute__((always_inline)) uint8_t hctl_byte(uint8_t ctrl)
{
    HCTL_CTRL_PORT = ctrl;
    HCTL_NOP2();
    return HCTL_DATA_PIN;
}

/* axis 0 = X (shoulder), 1 = Y (elbow) */
static inline __attribute__((always_inline)) int32_t hctl_read(uint8_t axis)
{
    uint8_t base = (uint8_t)((HCTL_CTRL_PORT & ~(HCTL_SEL_MASK | (1u << HCTL_OE) | (1u << HCTL_XY)))
                             | (axis ? (1u << HCTL_XY) : 0u));
    uint8_t b3, b2, b1, b0;
    b3 = hctl_byte(base | (1u << HCTL_SEL2));                       /* /OE low: latch, MSB */
    b2 = hctl_byte(base | (1u << HCTL_SEL1) | (1u << HCTL_SEL2));
    b1 = hctl_byte(base);
    b0 = hctl_byte(base | (1u << HCTL_SEL1));                       /* LSB */
    HCTL_CTRL_PORT = base | (1u << HCTL_OE) | (1u << HCTL_SEL1);    /* /OE high */
    return (int32_t)(((uint32_t)b3 << 24) | ((uint32_t)b2 << 16) | ((uint16_t)b1 << 8) | b0);
}

#endif
