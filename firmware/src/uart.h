/* USART0 at 1 Mbit/s 8N1 with interrupt-driven 256-byte RX and TX ring buffers. */
#ifndef PENDUBOT_UART_H
#define PENDUBOT_UART_H

#include <stdint.h>

void     uart_init(void);
uint8_t  uart_rx_available(void);
int16_t  uart_getc(void);                 /* -1 if empty */
uint8_t  uart_tx_free(void);
/* Queue n bytes if they all fit (a frame is never split); returns 1 if queued. */
uint8_t  uart_write(const uint8_t *data, uint8_t n);
extern volatile uint8_t uart_rx_overruns; /* ring full or USART data overrun (saturating) */

#endif
