/* The firmware's logic (device.h); hardware through hw.h and uart.h. */
#include "device.h"

#include "board.h"
#include "hw.h"
#include "protocol.h"
#include "uart.h"

/* ---- state shared with the sample tick ---- */
static volatile uint8_t  enabled, wd_tripped, supply_ok, saturated, dac_fault;
static volatile uint16_t cmd_code = PROTO_DAC_ZERO_CODE;
static volatile int16_t  cmd_mv;
static volatile uint8_t  cmd_seq;
static volatile uint16_t ticks_since_cmd, wd_ticks;
static volatile uint16_t period_us;
static volatile uint32_t t_us;
static volatile uint8_t  heartbeat, tick;
static volatile uint8_t  snap_ready, snap_overruns;
static volatile uint8_t  dac_fail_run;  /* consecutive ticks whose DAC write failed */
static volatile proto_sample_t snap;
static uint8_t supply_count;
static int16_t dac_held_mv;      /* output of the last write the DAC acknowledged */
static int16_t dac_inflight_mv;  /* output of the write on the bus */

/* ---- main-loop state ---- */
static uint8_t  flags_sticky;
static uint8_t  tx_seq;
static proto_configure_t cfg;
static proto_parser_t parser;
static uint16_t rx_errors_reported;
static uint8_t  last_rx_tick;

static void set_rate(uint16_t rate_hz, uint16_t watchdog_ms)
{
    uint32_t wd = (uint32_t)watchdog_ms * rate_hz / 1000u;
    HW_ATOMIC {
        period_us = (uint16_t)(1000000UL / rate_hz);
        wd_ticks = (uint16_t)(wd ? wd : 1u);
        hw_timer_set_rate(rate_hz);
    }
}

void dev_init(uint8_t sticky_flags, uint16_t supply_adc, uint8_t dac_ok)
{
    static const proto_configure_t defaults = {DEFAULT_RATE_HZ, DEFAULT_WATCHDOG_MS,
                                               DEFAULT_CPR1, DEFAULT_CPR2};
    HW_ATOMIC {
        enabled = wd_tripped = saturated = 0;
        hw_amp_enable(0);
        supply_ok = supply_adc > SUPPLY_OK_ADC;
        supply_count = 0;
        cmd_code = PROTO_DAC_ZERO_CODE;
        cmd_mv = 0;
        cmd_seq = 0;
        ticks_since_cmd = 0;
        t_us = 0;
        heartbeat = tick = snap_ready = snap_overruns = 0;
        dac_fault = !dac_ok;
        dac_fail_run = dac_ok ? 0u : DAC_FAULT_TICKS;
        dac_held_mv = dac_inflight_mv = 0;
    }
    flags_sticky = sticky_flags;
    tx_seq = 0;
    rx_errors_reported = 0;
    last_rx_tick = 0;
    proto_parser_init(&parser, PROTO_ACCEPT_ALL);
    cfg = defaults;
    set_rate(cfg.sample_rate_hz, cfg.watchdog_ms);
}

static void supply_update(uint16_t adc)
{
    if (supply_ok) {
        if (adc < SUPPLY_TRIP_ADC) {
            if (++supply_count >= SUPPLY_DEBOUNCE) { supply_ok = 0; supply_count = 0; }
        } else supply_count = 0;
    } else {
        if (adc > SUPPLY_OK_ADC) {
            if (++supply_count >= SUPPLY_DEBOUNCE) { supply_ok = 1; supply_count = 0; }
        } else supply_count = 0;
    }
}

void dev_tick(int32_t count1, int32_t count2, uint16_t supply_adc)
{
    uint8_t en, flags, dac;
    uint16_t code;
    int16_t mv;

    supply_update(supply_adc);

    dac = hw_dac_status();
    if (dac == HW_DAC_DONE) {
        dac_held_mv = dac_inflight_mv;
        dac_fail_run = 0;
    } else if (dac_fail_run < DAC_FAULT_TICKS) {
        dac_fail_run++;
    }
    if (dac_fail_run >= DAC_FAULT_TICKS) {
        dac_fault = 1;
        /* a write that has not ended in DAC_FAULT_TICKS periods will not end by itself */
        if (dac == HW_DAC_BUSY) { hw_dac_abort(); dac = HW_DAC_FAILED; }
    }

    en = enabled;
    if (en) {
        if (!supply_ok || dac_fault) {
            en = 0;
        } else if (++ticks_since_cmd > wd_ticks) {
            en = 0;
            wd_tripped = 1;
        }
        if (!en) { enabled = 0; hw_amp_enable(0); }
    }
    code = en ? cmd_code : PROTO_DAC_ZERO_CODE;
    mv = en ? cmd_mv : 0;
    if (dac != HW_DAC_BUSY) {
        hw_dac_start(code);
        dac_inflight_mv = mv;
    }
    /* the DAC acknowledged last tick's write: this one is expected to land as well;
     * otherwise it still holds what it acknowledged last */
    if (dac != HW_DAC_DONE && en) mv = dac_held_mv;

    t_us += period_us;
    flags = (uint8_t)((en ? PROTO_FLAG_ENABLED : 0u) | (supply_ok ? PROTO_FLAG_SUPPLY_OK : 0u)
                      | (wd_tripped ? PROTO_FLAG_WATCHDOG_TRIPPED : 0u)
                      | (saturated ? PROTO_FLAG_SATURATED : 0u)
                      | (dac_fault ? PROTO_FLAG_DAC_FAULT : 0u));
    if (snap_ready) snap_overruns++;
    snap.count1 = count1;
    snap.count2 = count2;
    snap.t_us = t_us;
    snap.flags = flags;
    snap.cmd_seq = cmd_seq;
    snap.out_mv = mv;
    snap_ready = 1;
    heartbeat = 1;
    tick++;
}

static void send(proto_msg_t *m)
{
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n;
    m->seq = tx_seq++;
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
    uint32_t e = (uint32_t)parser.err_crc + parser.err_length + parser.err_type
               + parser.err_truncated + uart_rx_overruns;
    return e > 0xFFFFu ? 0xFFFFu : (uint16_t)e;
}

static void handle(const proto_msg_t *m)
{
    switch (m->type) {
    case PROTO_T_COMMAND: {
        uint8_t sat;
        uint16_t code = proto_mv_to_dac(m->u.command_mv, &sat);
        int16_t mv = proto_dac_to_mv(code);
        HW_ATOMIC {
            cmd_seq = m->seq;
            saturated = sat;
            if (enabled) {
                cmd_code = code;
                cmd_mv = mv;
                ticks_since_cmd = 0;
            }
        }
        break;
    }
    case PROTO_T_ENABLE: {
        uint8_t nak = 0;
        HW_ATOMIC {
            if (!supply_ok) {
                nak = PROTO_NAK_SUPPLY_LOW;
            } else if (dac_fail_run) {  /* the DAC's last write failed: no cut-off test */
                nak = PROTO_NAK_DAC_FAULT;
            } else {
                cmd_code = PROTO_DAC_ZERO_CODE;  /* 0 V until the first COMMAND */
                cmd_mv = 0;
                saturated = 0;
                wd_tripped = 0;
                dac_fault = 0;
                ticks_since_cmd = 0;
                enabled = 1;
                hw_amp_enable(1);
            }
        }
        if (nak) send_nak(m->type, m->seq, nak);
        else send_ack(m->type, m->seq);
        break;
    }
    case PROTO_T_DISABLE:
        HW_ATOMIC {
            enabled = 0;
            hw_amp_enable(0);
            cmd_code = PROTO_DAC_ZERO_CODE;
            cmd_mv = 0;
        }
        send_ack(m->type, m->seq);
        break;
    case PROTO_T_CONFIGURE:
        if (enabled) { send_nak(m->type, m->seq, PROTO_NAK_NOT_ALLOWED); break; }
        if (!proto_configure_valid(&m->u.configure)) {
            send_nak(m->type, m->seq, PROTO_NAK_BAD_VALUE);
            break;
        }
        cfg = m->u.configure;
        set_rate(cfg.sample_rate_hz, cfg.watchdog_ms);
        send_ack(m->type, m->seq);
        break;
    case PROTO_T_PING: {
        proto_msg_t r;
        r.type = PROTO_T_PONG;
        r.u.pong.protocol_version = PROTO_VERSION;
        r.u.pong.fw_major = FW_VERSION_MAJOR;
        r.u.pong.fw_minor = FW_VERSION_MINOR;
        r.u.pong.fw_patch = FW_VERSION_PATCH;
        r.u.pong.sample_rate_hz = cfg.sample_rate_hz;
        r.u.pong.watchdog_ms = cfg.watchdog_ms;
        r.u.pong.cpr1 = cfg.cpr1;
        r.u.pong.cpr2 = cfg.cpr2;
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
    HW_ATOMIC {
        s = *(proto_sample_t *)&snap;
        snap_ready = 0;
        lost = snap_overruns;
        snap_overruns = 0;
    }
    tx_seq = (uint8_t)(tx_seq + lost);  /* overwritten samples show as SEQ gaps */
    e = rx_errors();
    if (e != rx_errors_reported) { s.flags |= PROTO_FLAG_RX_ERROR; rx_errors_reported = e; }
    s.flags |= flags_sticky;
    proto_encode_sample(buf, tx_seq, &s);
    tx_seq++;           /* consumed even if the frame is dropped: the host sees the gap */
    uart_write(buf, PROTO_SAMPLE_FRAME);
}

static void poll_frames(void)
{
    proto_msg_t m;
    uint8_t ev;
    while ((ev = proto_parser_poll(&parser, &m)) != PROTO_EV_NONE)
        if (ev == PROTO_EV_FRAME) handle(&m);
}

void dev_loop_pass(void)
{
    uint8_t k;
    int16_t c;
    if (heartbeat) {  /* both the sample tick and this loop are alive */
        heartbeat = 0;
        hw_wdt_reset();
    }
    /* bounded, and cut short by a waiting snapshot: a flood of input must not keep the
     * loop from sending samples and petting the watchdog */
    for (k = 0; k < RX_BYTES_PER_PASS && !snap_ready && (c = uart_getc()) >= 0; k++) {
        last_rx_tick = tick;
        proto_parser_push(&parser, (uint8_t)c);
        poll_frames();
    }
    if (parser.n && (uint8_t)(tick - last_rx_tick) >= RX_IDLE_FLUSH_TICKS) {
        while (proto_parser_flush(&parser)) poll_frames();
    }
    if (snap_ready) send_sample();
    hw_led(enabled || (tick & 0x80u));
}
