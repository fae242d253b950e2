#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "board.h"

/* 256-entry rings indexed by uint8_t: wrap-around is free */
static volatile uint8_t rx_buf[256], tx_buf[256];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;
volatile uint8_t uart_rx_overruns;

void uart_init(void)
{
    UBRR0H = 0;
    UBRR0L = UART_UBRR;
    UCSR0A = (1u << U2X0);
    UCSR0C = (1u << UCSZ01) | (1u << UCSZ00);               /* 8N1 */
    UCSR0B = (1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0);
}

ISR(USART0_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)(rx_head + 1);
    if (status & ((1u << DOR0) | (1u << FE0))) {
        if (uart_rx_overruns != 0xFF) uart_rx_overruns++;
    }
    if (next == rx_tail) {
        if (uart_rx_overruns != 0xFF) uart_rx_overruns++;
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
}

ISR(USART0_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1u << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)(tx_tail + 1);
}

uint8_t uart_rx_available(void) { return (uint8_t)(rx_head - rx_tail); }

int16_t uart_getc(void)
{
    uint8_t c;
    if (rx_head == rx_tail) return -1;
    c = rx_buf[rx_tail];
    rx_tail = (uint8_t)(rx_tail + 1);
    return c;
}

uint8_t uart_tx_free(void) { return (uint8_t)(255u - (uint8_t)(tx_head - tx_tail)); }

uint8_t uart_write(const uint8_t *data, uint8_t n)
{
    uint8_t i, h;
    if (uart_tx_free() < n) return 0;
    h = tx_head;
    for (i = 0; i < n; i++) tx_buf[(uint8_t)(h + i)] = data[i];
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        tx_head = (uint8_t)(h + n);
        UCSR0B |= (1u << UDRIE0);
    }
    return 1;
}
