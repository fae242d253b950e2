/*
 * Pendubot I/O shield on an Arduino Mega 2560 (ATmega2560 @ 16 MHz): pin mapping,
 * thresholds and defaults.  Documented in docs/serial-protocol.md ("Firmware").
 *
 *  Signal                 AVR pin      Arduino  Notes
 *  HCTL-2032 D0..D7       PA0..PA7     D22..D29 data bus, input
 *  HCTL-2032 /OE          PC0          D37      low: latch (inhibit) and drive the bus
 *  HCTL-2032 SEL1         PC1          D36      byte select, see hctl2032.h
 *  HCTL-2032 SEL2         PC2          D35
 *  HCTL-2032 X/Y          PC3          D34      low: X = shoulder (axis 1), high: Y = elbow
 *  HCTL-2032 EN1          PC4          D33      EN1=1, EN2=0: 4x quadrature
 *  HCTL-2032 EN2          PC5          D32
 *  HCTL-2032 /RSTX        PC6          D31      counter reset, active low
 *  HCTL-2032 /RSTY        PC7          D30
 *  HCTL-2032 CLK          PB4 (OC2A)   D10      8 MHz from Timer2 (CTC toggle)
 *  MCP4725 SCL / SDA      PD0 / PD1    D21/D20  TWI 400 kHz, address 0x60 (A0 = GND)
 *  Amplifier enable       PG0          D41      high: enabled.  NEEDS an external
 *                                               pull-down: pins float during reset and
 *                                               the MCP4725 keeps its last output.
 *  12 V supply sense      PF0 (ADC0)   A0       divider 30k / 10k: Vadc = V12 / 4
 *  Status LED             PB7          D13      on: enabled; blinks: disabled
 *  USART0 RX / TX         PE0 / PE1    D0/D1    to the ATmega16U2 USB bridge, 1 Mbit/s
 */
#ifndef PENDUBOT_BOARD_H
#define PENDUBOT_BOARD_H

#define FW_VERSION_MAJOR 0
#define FW_VERSION_MINOR 1
#define FW_VERSION_PATCH 0

#define UART_BAUD        1000000UL  /* U2X0 = 1, UBRR0 = 1 at 16 MHz: 0 % error */
#define UART_UBRR        1u

/* HCTL-2032 bus */
#define HCTL_DATA_PIN    PINA
#define HCTL_DATA_DDR    DDRA
#define HCTL_CTRL_PORT   PORTC
#define HCTL_CTRL_DDR    DDRC
#define HCTL_OE          0   /* PC0 */
#define HCTL_SEL1        1   /* PC1 */
#define HCTL_SEL2        2   /* PC2 */
#define HCTL_XY          3   /* PC3 */
#define HCTL_EN1         4   /* PC4 */
#define HCTL_EN2         5   /* PC5 */
#define HCTL_RSTX        6   /* PC6 */
#define HCTL_RSTY        7   /* PC7 */

/* amplifier enable and LED */
#define AMP_EN_PORT      PORTG
#define AMP_EN_DDR       DDRG
#define AMP_EN_BIT       0
#define LED_PORT         PORTB
#define LED_DDR          DDRB
#define LED_BIT          7

/* MCP4725 */
#define MCP4725_ADDR     0x60u     /* 7-bit address with A0 = GND */
#define TWI_TWBR         12u       /* 16 MHz / (16 + 2*12) = 400 kHz, prescaler 1 */

/*
 * Supply monitor: ADC0, AVcc reference (5 V), 10 bit; divider 30k/10k -> ratio 1/4.
 * ADC = V12 / 4 / 5 V * 1024.  Trip below 10.5 V (537), recover above 11.0 V (563),
 * after SUPPLY_DEBOUNCE consecutive samples (3 samples = 2.4 ms at 1.25 kHz).
 */
#define SUPPLY_ADC_CHANNEL   0u
#define SUPPLY_TRIP_ADC      537u  /* 10.5 V */
#define SUPPLY_OK_ADC        563u  /* 11.0 V */
#define SUPPLY_DEBOUNCE      3u

/* Timer1 ticks at F_CPU / 8 = 2 MHz: OCR1A = 2e6 / rate - 1 */
#define TIMER1_HZ            2000000UL

#define DEFAULT_RATE_HZ      1000u
#define DEFAULT_WATCHDOG_MS  50u
#define DEFAULT_CPR1         8192UL   /* 2048 lines x4, shoulder (seed 001) */
#define DEFAULT_CPR2         4096UL   /* 1024 lines x4, elbow */

/* RX idle time after which a partial frame is given up (in sample ticks) */
#define RX_IDLE_FLUSH_TICKS  3u

/* Received bytes parsed per main-loop pass, at most: ~120 us of parsing garbage, a quarter
 * of the shortest sample period (docs/serial-protocol.md, "Firmware") */
#define RX_BYTES_PER_PASS    8u

/* Consecutive ticks whose DAC write failed (not acknowledged, or still on the bus a period
 * later) that latch the DAC fault and drop the amplifier enable */
#define DAC_FAULT_TICKS      3u

#endif
