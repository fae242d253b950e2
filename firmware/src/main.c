/*
 * Pendubot USB I/O module firmware (Arduino Mega 2560, bare metal, avr-libc).
 *
 * Timer1 compare-A interrupt at the sample rate (default 1 kHz, 1.25 kHz as seed 001):
 *   1. latch and read both HCTL-2032 counters (interrupts still off: fixed latency)
 *   2. sei(): from here on the USART RX interrupt may preempt (1 Mbit/s = 1 byte/10 us)
 *   3. supply monitor (ADC0, conversion started one tick earlier), command watchdog
 *   4. start the MCP4725 write of this tick's output (TWI interrupt finishes it)
 *   5. snapshot {counts, time, flags, cmd seq, output} for the main loop
 * Main loop: parse host frames (protocol.c), act on them, frame the snapshot as a
 * SAMPLE into the TX ring, pet the AVR watchdog only if the sample ISR also ran.
 *
 * Safety: output forced to 0 V and the amplifier enable dropped when no COMMAND arrives
 * within the watchdog timeout (latched: FLAG_WATCHDOG_TRIPPED until the next ENABLE) or
 * the 12 V supply sags (FLAG_SUPPLY_OK cleared; ENABLE is refused with NAK SUPPLY_LOW).
 * A hung main loop or a dead timer interrupt resets the MCU through the AVR hardware
 * watchdog (60 ms); FLAG_WDT_RESET then stays set in every SAMPLE.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "board.h"
#include "hctl2032.h"
#include "mcp4725.h"
#include "protocol.h"
#include "uart.h"

/* ---- state shared with the sample ISR ---- */
static volatile uint8_t  g_enabled, g_wd_tripped, g_supply_ok, g_saturated;
static volatile uint16_t g_cmd_code = PROTO_DAC_ZERO_CODE;
static volatile int16_t  g_cmd_mv;
static volatile uint8_t  g_cmd_seq;
static volatile uint16_t g_ticks_since_cmd, g_wd_ticks;
static volatile uint16_t g_period_us;
static volatile uint32_t g_t_us;
static volatile uint8_t  g_heartbeat, g_tick;
static volatile uint8_t  g_snap_ready, g_snap_overruns;
static volatile proto_sample_t g_snap;
static uint8_t g_supply_count;

/* ---- main-loop state ---- */
static uint8_t  g_flags_sticky;     /* FLAG_WDT_RESET */
static uint8_t  g_tx_seq;
static proto_configure_t g_cfg = {DEFAULT_RATE_HZ, DEFAULT_WATCHDOG_MS, DEFAULT_CPR1, DEFAULT_CPR2};
static proto_parser_t g_parser;
static uint16_t g_rx_errors_reported;
static uint8_t  g_mcusr __attribute__((section(".noinit")));  /* .init3 runs before .bss is cleared */

/* Read and clear the reset cause before anything else, and stop a watchdog that is still
 * running after a watchdog reset (avr-libc recommendation). */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    g_mcusr = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

static inline void amp_enable(uint8_t on)
{
    if (on) AMP_EN_PORT |= (1u << AMP_EN_BIT);
    else AMP_EN_PORT &= (uint8_t)~(1u << AMP_EN_BIT);
}

static void timer1_set_rate(uint16_t rate_hz, uint16_t watchdog_ms)
{
    uint32_t wd = (uint32_t)watchdog_ms * rate_hz / 1000u;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        TCCR1B = 0;
        TCCR1A = 0;
        TCNT1 = 0;
        OCR1A = (uint16_t)(TIMER1_HZ / rate_hz - 1u);
        g_period_us = (uint16_t)(1000000UL / rate_hz);
        g_wd_ticks = (uint16_t)(wd ? wd : 1u);
        TIFR1 = (1u << OCF1A);
        TIMSK1 = (1u << OCIE1A);
        TCCR1B = (1u << WGM12) | (1u << CS11);  /* CTC, clk/8 = 2 MHz */
    }
}

static void adc_init(void)
{
    ADMUX = (1u << REFS0) | SUPPLY_ADC_CHANNEL;                  /* AVcc reference */
    ADCSRB = 0;
    DIDR0 = (1u << SUPPLY_ADC_CHANNEL);
    ADCSRA = (1u << ADEN) | (1u << ADPS2) | (1u << ADPS1) | (1u << ADPS0);  /* 125 kHz */
    ADCSRA |= (1u << ADSC);
    while (ADCSRA & (1u << ADSC)) {}
    g_supply_ok = ADC > SUPPLY_OK_ADC;
    ADCSRA |= (1u << ADSC);
}

ISR(TIMER1_COMPA_vect)
{
    int32_t c1 = hctl_read(0);
    int32_t c2 = hctl_read(1);
    uint16_t adc, code;
    uint8_t flags, en;
    sei();

    adc = ADC;
    ADCSRA |= (1u << ADSC);
    if (g_supply_ok) {
        if (adc < SUPPLY_TRIP_ADC) {
            if (++g_supply_count >= SUPPLY_DEBOUNCE) { g_supply_ok = 0; g_supply_count = 0; }
        } else g_supply_count = 0;
    } else {
        if (adc > SUPPLY_OK_ADC) {
            if (++g_supply_count >= SUPPLY_DEBOUNCE) { g_supply_ok = 1; g_supply_count = 0; }
        } else g_supply_count = 0;
    }

    en = g_enabled;
    if (en) {
        if (!g_supply_ok) {
            en = 0;
        } else if (++g_ticks_since_cmd > g_wd_ticks) {
            en = 0;
            g_wd_tripped = 1;
        }
        if (!en) { g_enabled = 0; amp_enable(0); }
    }
    code = en ? g_cmd_code : PROTO_DAC_ZERO_CODE;
    mcp4725_start(code);  /* busy only if the previous write is stuck: retried next tick */

    g_t_us += g_period_us;
    flags = (uint8_t)((en ? PROTO_FLAG_ENABLED : 0u) | (g_supply_ok ? PROTO_FLAG_SUPPLY_OK : 0u)
                      | (g_wd_tripped ? PROTO_FLAG_WATCHDOG_TRIPPED : 0u)
                      | (g_saturated ? PROTO_FLAG_SATURATED : 0u));
    if (g_snap_ready) g_snap_overruns++;
    g_snap.count1 = c1;
    g_snap.count2 = c2;
    g_snap.t_us = g_t_us;
    g_snap.flags = flags;
    g_snap.cmd_seq = g_cmd_seq;
    g_snap.out_mv = en ? g_cmd_mv : 0;
    g_snap_ready = 1;
    g_heartbeat = 1;
    g_tick++;
}

static void send(proto_msg_t *m)
{
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n;
    m->seq = g_tx_seq++;
    n = proto_encode(buf, m);
    uart_write(buf, n);  /* dropped if the ring is full: the host times out and retries */
}

static void send_ack(uint8_t type, uint8_t seq)
{
    proto_msg_t m;
    m.type = PROTO_T_ACK;
    m.u.ack.acked_type = type;
    m.u.ack.acked_seq = seq;
    send(&m);
}

static void send_nak(uint8_t type, uint8_t seq, uint8_t code)
{
    proto_msg_t m;
    m.type = PROTO_T_NAK;
    m.u.nak.rejected_type = type;
    m.u.nak.rejected_seq = seq;
    m.u.nak.code = code;
    send(&m);
}

static uint16_t rx_errors(void)
{
    uint32_t e = (uint32_t)g_parser.err_crc + g_parser.err_length + g_parser.err_type
               + g_parser.err_truncated + uart_rx_overruns;
    return e > 0xFFFFu ? 0xFFFFu : (uint16_t)e;
}

static void handle(const proto_msg_t *m)
{
    switch (m->type) {
    case PROTO_T_COMMAND: {
        uint8_t sat;
        uint16_t code = proto_mv_to_dac(m->u.command_mv, &sat);
        int16_t mv = proto_dac_to_mv(code);
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
            g_cmd_seq = m->seq;
            g_saturated = sat;
            if (g_enabled) {
                g_cmd_code = code;
                g_cmd_mv = mv;
                g_ticks_since_cmd = 0;
            }
        }
        break;
    }
    case PROTO_T_ENABLE:
        if (!g_supply_ok) { send_nak(m->type, m->seq, PROTO_NAK_SUPPLY_LOW); break; }
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
            g_cmd_code = PROTO_DAC_ZERO_CODE;  /* 0 V until the first COMMAND */
            g_cmd_mv = 0;
            g_saturated = 0;
            g_wd_tripped = 0;
            g_ticks_since_cmd = 0;
            g_enabled = 1;
            amp_enable(1);
        }
        send_ack(m->type, m->seq);
        break;
    case PROTO_T_DISABLE:
        ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
            g_enabled = 0;
            amp_enable(0);
            g_cmd_code = PROTO_DAC_ZERO_CODE;
            g_cmd_mv = 0;
        }
        send_ack(m->type, m->seq);
        break;
    case PROTO_T_CONFIGURE:
        if (g_enabled) { send_nak(m->type, m->seq, PROTO_NAK_NOT_ALLOWED); break; }
        if (!proto_configure_valid(&m->u.configure)) {
            send_nak(m->type, m->seq, PROTO_NAK_BAD_VALUE);
            break;
        }
        g_cfg = m->u.configure;
        timer1_set_rate(g_cfg.sample_rate_hz, g_cfg.watchdog_ms);
        send_ack(m->type, m->seq);
        break;
    case PROTO_T_PING: {
        proto_msg_t r;
        r.type = PROTO_T_PONG;
        r.u.pong.protocol_version = PROTO_VERSION;
        r.u.pong.fw_major = FW_VERSION_MAJOR;
        r.u.pong.fw_minor = FW_VERSION_MINOR;
        r.u.pong.fw_patch = FW_VERSION_PATCH;
        r.u.pong.sample_rate_hz = g_cfg.sample_rate_hz;
        r.u.pong.watchdog_ms = g_cfg.watchdog_ms;
        r.u.pong.cpr1 = g_cfg.cpr1;
        r.u.pong.cpr2 = g_cfg.cpr2;
        r.u.pong.nonce = m->u.ping_nonce;
        r.u.pong.rx_errors = rx_errors();
        send(&r);
        break;
    }
    default:  /* a well-formed device->host frame sent to the device */
        send_nak(m->type, m->seq, PROTO_NAK_UNKNOWN_TYPE);
        break;
    }
}

static void send_sample(void)
{
    proto_sample_t s;
    uint8_t buf[PROTO_SAMPLE_FRAME];
    uint8_t lost;
    uint16_t e;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        s = *(proto_sample_t *)&g_snap;
        g_snap_ready = 0;
        lost = g_snap_overruns;
        g_snap_overruns = 0;
    }
    g_tx_seq = (uint8_t)(g_tx_seq + lost);  /* overwritten samples show as SEQ gaps */
    e = rx_errors();
    if (e != g_rx_errors_reported) { s.flags |= PROTO_FLAG_RX_ERROR; g_rx_errors_reported = e; }
    s.flags |= g_flags_sticky;
    proto_encode_sample(buf, g_tx_seq, &s);
    g_tx_seq++;           /* consumed even if the frame is dropped: the host sees the gap */
    uart_write(buf, PROTO_SAMPLE_FRAME);
}

int main(void)
{
    uint8_t last_rx_tick = 0;
    proto_msg_t m;

    AMP_EN_DDR |= (1u << AMP_EN_BIT);
    amp_enable(0);
    LED_DDR |= (1u << LED_BIT);
    if (g_mcusr & (1u << WDRF)) g_flags_sticky |= PROTO_FLAG_WDT_RESET;

    mcp4725_init();
    mcp4725_write_blocking(PROTO_DAC_ZERO_CODE);  /* 0 V before anything else */
    hctl_init();
    uart_init();
    adc_init();
    proto_parser_init(&g_parser, PROTO_ACCEPT_ALL);
    timer1_set_rate(g_cfg.sample_rate_hz, g_cfg.watchdog_ms);
    wdt_enable(WDTO_60MS);
    sei();

    for (;;) {
        int16_t c;
        uint8_t ev;
        if (g_heartbeat) {  /* both the ISR and this loop are alive */
            g_heartbeat = 0;
            wdt_reset();
        }
        while ((c = uart_getc()) >= 0) {
            last_rx_tick = g_tick;
            proto_parser_push(&g_parser, (uint8_t)c);
            while ((ev = proto_parser_poll(&g_parser, &m)) != PROTO_EV_NONE)
                if (ev == PROTO_EV_FRAME) handle(&m);
        }
        if (g_parser.n && (uint8_t)(g_tick - last_rx_tick) >= RX_IDLE_FLUSH_TICKS) {
            while (proto_parser_flush(&g_parser))
                while ((ev = proto_parser_poll(&g_parser, &m)) != PROTO_EV_NONE)
                    if (ev == PROTO_EV_FRAME) handle(&m);
        }
        if (g_snap_ready) send_sample();
        if (g_enabled) LED_PORT |= (1u << LED_BIT);
        else if (g_tick & 0x80u) LED_PORT |= (1u << LED_BIT);
        else LED_PORT &= (uint8_t)~(1u << LED_BIT);
    }
}
