/*
 * Host test of the firmware logic (src/device.c) with the hardware faked: the fakes are
 * the I/O (DAC bus, amplifier enable, LED, watchdog, UART rings), everything else is the
 * code that runs on the ATmega2560.  Host frames are built and device frames parsed with
 * the firmware's own codec (protocol.c).
 *   - DAC health: a write the DAC does not acknowledge or that hangs on the bus is not
 *     reported as applied; DAC_FAULT_TICKS failing ticks in a row drop the amplifier
 *     enable and latch FLAG_DAC_FAULT; ENABLE is refused (NAK DAC_FAULT) while the DAC's
 *     last write failed and clears the latch once it works again.
 *   - A flood of received bytes, with the sample interrupt firing at the line rate, leaves
 *     every sample sent and the watchdog petted every period.
 */
#include "board.h"
#include "device.h"
#include "hw.h"
#include "protocol.h"
#include "uart.h"

#include <stdio.h>
#include <string.h>

static int failures, checks;
#define CHECK(cond, ...) do { checks++; if (!(cond)) { failures++; \
    fprintf(stderr, "FAIL %s:%d: ", __func__, __LINE__); fprintf(stderr, __VA_ARGS__); \
    fprintf(stderr, "\n"); } } while (0)

#define SUPPLY_GOOD_ADC 700u   /* 15.6 V */

/* ------------------------------------ the fakes ------------------------------------ */
enum { DAC_ACKS, DAC_NACKS, DAC_HANGS };      /* what the DAC does with the next write */
static struct {
    uint8_t mode;
    uint8_t pending, pending_outcome;
    uint16_t pending_code;
    uint8_t status;
    uint16_t held;          /* code on the DAC's output */
    int starts, aborts;
} dac;
static uint8_t amp_on, led_on;
static int wdt_pets;
static uint16_t timer_rate;

uint8_t hw_dac_status(void)
{
    if (dac.pending && dac.pending_outcome != DAC_HANGS) {
        dac.pending = 0;
        if (dac.pending_outcome == DAC_ACKS) { dac.held = dac.pending_code; dac.status = HW_DAC_DONE; }
        else dac.status = HW_DAC_FAILED;
    }
    return dac.pending ? HW_DAC_BUSY : dac.status;
}

void hw_dac_start(uint16_t code)
{
    CHECK(!dac.pending, "DAC write started while one is on the bus");
    dac.pending = 1;
    dac.pending_code = code;
    dac.pending_outcome = dac.mode;
    dac.starts++;
}

void hw_dac_abort(void) { dac.pending = 0; dac.status = HW_DAC_FAILED; dac.aborts++; }
void hw_amp_enable(uint8_t on) { amp_on = on; }
void hw_led(uint8_t on) { led_on = on; }
void hw_wdt_reset(void) { wdt_pets++; }
void hw_timer_set_rate(uint16_t rate_hz) { timer_rate = rate_hz; }

/* UART: received bytes come from rx[] (then from a flood source, if set); sent bytes are
 * parsed into out[] as the host would. */
static uint8_t rx[4096];
static size_t rx_n, rx_i;
static long flood_left;          /* flood bytes still to deliver */
static uint32_t flood_state;
static uint8_t (*flood_byte)(void);
static int bytes_per_tick;       /* >0: the sample interrupt fires every N bytes read */
static int rx_since_tick, ticks;
static long rx_read;
volatile uint8_t uart_rx_overruns;

static proto_parser_t host;
static proto_msg_t out[4096];
static int n_out;

static void tick(void);

int16_t uart_getc(void)
{
    int16_t c;
    if (rx_i < rx_n) c = rx[rx_i++];
    else if (flood_left > 0) { flood_left--; c = flood_byte(); }
    else return -1;
    rx_read++;
    if (bytes_per_tick && ++rx_since_tick >= bytes_per_tick) { rx_since_tick = 0; tick(); }
    return c;
}

uint8_t uart_write(const uint8_t *data, uint8_t n)
{
    uint8_t i, ev;
    for (i = 0; i < n; i++) {
        proto_parser_push(&host, data[i]);
        while ((ev = proto_parser_poll(&host, &out[n_out])) != PROTO_EV_NONE) {
            CHECK(ev == PROTO_EV_FRAME, "device sent a bad frame (event %u)", ev);
            if (ev == PROTO_EV_FRAME && n_out < (int)(sizeof out / sizeof out[0]) - 1) n_out++;
        }
    }
    return 1;
}

/* ------------------------------------ helpers -------------------------------------- */
static uint8_t host_seq;
static int32_t enc_count;

static void reset(uint8_t dac_boot_ok)
{
    memset(&dac, 0, sizeof dac);
    dac.held = PROTO_DAC_ZERO_CODE;
    dac.status = dac_boot_ok ? HW_DAC_DONE : HW_DAC_FAILED;  /* the start-up write */
    amp_on = led_on = 0;
    wdt_pets = 0;
    rx_n = rx_i = 0;
    flood_left = 0;
    bytes_per_tick = rx_since_tick = ticks = 0;
    rx_read = 0;
    uart_rx_overruns = 0;
    proto_parser_init(&host, PROTO_ACCEPT_DEVICE_TO_HOST);
    n_out = 0;
    host_seq = 0;
    enc_count = 0;
    dev_init(0, SUPPLY_GOOD_ADC, dac_boot_ok);
}

static void tick(void)
{
    ticks++;
    enc_count++;
    dev_tick(enc_count, -enc_count, SUPPLY_GOOD_ADC);
}

static void pass(void) { dev_loop_pass(); }

/* until the receive queue is empty */
static void passes(void)
{
    int i;
    for (i = 0; i < 1000 && rx_i < rx_n; i++) pass();
    pass();
}

static void host_send(uint8_t type, int16_t mv)
{
    proto_msg_t m;
    memset(&m, 0, sizeof m);
    m.type = type;
    m.seq = host_seq++;
    if (type == PROTO_T_COMMAND) m.u.command_mv = mv;
    rx_n += proto_encode(rx + rx_n, &m);
}

static const proto_msg_t *last_of(uint8_t type)
{
    int i;
    for (i = n_out - 1; i >= 0; i--)
        if (out[i].type == type) return &out[i];
    return NULL;
}

/* one period: the tick, then the main loop sends its sample */
static const proto_sample_t *period(void)
{
    const proto_msg_t *s;
    int before = n_out;
    tick();
    passes();
    s = last_of(PROTO_T_SAMPLE);
    CHECK(s && n_out > before, "no SAMPLE after a tick");
    return s ? &s->u.sample : NULL;
}

/* one period with a COMMAND received before its tick */
static const proto_sample_t *command_period(int16_t command_mv)
{
    host_send(PROTO_T_COMMAND, command_mv);
    passes();
    return period();
}

static int16_t mv_of(int16_t command_mv) { return proto_dac_to_mv(proto_mv_to_dac(command_mv, NULL)); }

/* enabled, with command_mv written and acknowledged */
static void enable_and_command(int16_t command_mv)
{
    const proto_msg_t *a;
    host_send(PROTO_T_ENABLE, 0);
    passes();
    a = last_of(PROTO_T_ACK);
    CHECK(a && a->u.ack.acked_type == PROTO_T_ENABLE && amp_on, "ENABLE not acknowledged");
    host_send(PROTO_T_COMMAND, command_mv);
    passes();
    period();
    period();
    CHECK(dac.held == proto_mv_to_dac(command_mv, NULL), "DAC holds %u", dac.held);
}

/* ------------------------------------- tests --------------------------------------- */
static void test_healthy_dac_reports_the_written_output(void)
{
    const proto_sample_t *s;
    reset(1);
    enable_and_command(1234);
    s = period();
    CHECK(s->out_mv == mv_of(1234), "out_mv %d", s->out_mv);
    CHECK(s->flags == (PROTO_FLAG_ENABLED | PROTO_FLAG_SUPPLY_OK), "flags 0x%02x", s->flags);
    CHECK(amp_on && dac.aborts == 0, "amp %u aborts %d", amp_on, dac.aborts);
}

static void dac_failure_trips(uint8_t mode, const char *what)
{
    const proto_sample_t *s;
    int k;
    reset(1);
    enable_and_command(1234);
    dac.mode = mode;
    s = command_period(3000);  /* this tick's write is the first to fail; the DAC took the last one */
    CHECK(s->out_mv == mv_of(3000) && (s->flags & PROTO_FLAG_ENABLED), "%s: first tick", what);
    for (k = 1; k < (int)DAC_FAULT_TICKS; k++) {
        s = command_period(3000);
        CHECK(s->flags & PROTO_FLAG_ENABLED, "%s: tripped after %d failing ticks", what, k);
        CHECK(!(s->flags & PROTO_FLAG_DAC_FAULT), "%s: fault after %d failing ticks", what, k);
        CHECK(s->out_mv == mv_of(1234), "%s: out_mv %d is not what the DAC holds (%d)", what,
              s->out_mv, mv_of(1234));
        CHECK(amp_on, "%s: amplifier off early", what);
    }
    s = command_period(3000);
    CHECK(!amp_on, "%s: amplifier still enabled after %u failing ticks", what, DAC_FAULT_TICKS);
    CHECK((s->flags & PROTO_FLAG_DAC_FAULT) && !(s->flags & PROTO_FLAG_ENABLED) && s->out_mv == 0,
          "%s: trip sample flags 0x%02x out_mv %d", what, s->flags, s->out_mv);
    CHECK(mode != DAC_HANGS || dac.aborts == 1, "%s: %d aborts", what, dac.aborts);

    /* latched while the DAC still fails: ENABLE refused, COMMAND ignored */
    for (k = 0; k < 5; k++) {
        s = command_period(3000);
        CHECK((s->flags & PROTO_FLAG_DAC_FAULT) && !amp_on, "%s: latch", what);
    }
    host_send(PROTO_T_ENABLE, 0);
    passes();
    {
        const proto_msg_t *n = last_of(PROTO_T_NAK);
        CHECK(n && n->u.nak.rejected_type == PROTO_T_ENABLE && n->u.nak.code == PROTO_NAK_DAC_FAULT
              && !amp_on, "%s: ENABLE not refused while the DAC fails", what);
    }
    /* the DAC works again: the latch stays until ENABLE, which now succeeds */
    dac.mode = DAC_ACKS;
    if (mode == DAC_HANGS) period();  /* the hung write is aborted, the next one lands */
    period();
    s = period();
    CHECK((s->flags & PROTO_FLAG_DAC_FAULT) && !amp_on, "%s: latch cleared without ENABLE", what);
    CHECK(dac.held == PROTO_DAC_ZERO_CODE, "%s: DAC holds %u while disabled", what, dac.held);
    enable_and_command(500);
    s = period();
    CHECK(s->flags == (PROTO_FLAG_ENABLED | PROTO_FLAG_SUPPLY_OK) && s->out_mv == mv_of(500),
          "%s: after re-ENABLE flags 0x%02x out_mv %d", what, s->flags, s->out_mv);
}

static void test_dac_nack_trips(void) { dac_failure_trips(DAC_NACKS, "NACK"); }
static void test_dac_hang_trips(void) { dac_failure_trips(DAC_HANGS, "hung bus"); }

static void test_isolated_dac_failures_do_not_trip(void)
{
    const proto_sample_t *s = NULL;
    int k;
    reset(1);
    enable_and_command(1234);
    for (k = 0; k < 40; k++) {  /* DAC_FAULT_TICKS - 1 failures, then one good write */
        dac.mode = (k % DAC_FAULT_TICKS) == DAC_FAULT_TICKS - 1 ? DAC_ACKS : DAC_NACKS;
        s = command_period(1234);
    }
    CHECK(amp_on && s && (s->flags & PROTO_FLAG_ENABLED) && !(s->flags & PROTO_FLAG_DAC_FAULT),
          "tripped on isolated failures");
}

static void test_dead_dac_at_boot(void)
{
    const proto_sample_t *s;
    const proto_msg_t *n;
    reset(0);
    dac.mode = DAC_NACKS;
    s = period();
    CHECK(s->flags & PROTO_FLAG_DAC_FAULT, "boot write failure not reported: 0x%02x", s->flags);
    host_send(PROTO_T_ENABLE, 0);
    passes();
    n = last_of(PROTO_T_NAK);
    CHECK(n && n->u.nak.code == PROTO_NAK_DAC_FAULT && !amp_on, "ENABLE with a dead DAC");
}

static uint8_t random_byte(void)
{
    flood_state = flood_state * 1664525u + 1013904223u;
    return (uint8_t)(flood_state >> 24);
}

/* sync pairs with the longest LEN: every third byte opens a 39-byte candidate */
static uint8_t candidate_byte(void)
{
    static const uint8_t pat[3] = {PROTO_SYNC0, PROTO_SYNC1, PROTO_MAX_PAYLOAD};
    return pat[flood_state++ % 3];
}

/* The line full of src() bytes for n_ticks periods, the sample interrupt every
 * line_bytes_per_tick bytes read: 100 is 1 Mbit/s at 1 kHz; fewer stands for bytes that
 * take longer to parse than a period's worth of them takes to arrive. */
static void flood(uint8_t (*src)(void), int line_bytes_per_tick, const char *what)
{
    int k, gaps = 0, samples = 0, sample_ticks_missed = 0;
    long passes_run = 0, max_per_pass = 0;
    int last_seq = -1;
    const int n_ticks = 200;
    reset(1);
    flood_byte = src;
    flood_state = 12345;
    bytes_per_tick = line_bytes_per_tick;
    flood_left = (long)n_ticks * bytes_per_tick;
    while (flood_left > 0 && passes_run < 100000) {
        long before = rx_read;
        int ticks_before = ticks;
        pass();
        passes_run++;
        if (rx_read - before > max_per_pass) max_per_pass = rx_read - before;
        if (ticks - ticks_before > 1) sample_ticks_missed += ticks - ticks_before - 1;
    }
    pass();
    for (k = 0; k < n_out; k++) {
        if (out[k].type != PROTO_T_SAMPLE) continue;
        if (last_seq >= 0 && out[k].seq != (uint8_t)(last_seq + 1)) gaps++;
        last_seq = out[k].seq;
        samples++;
    }
    CHECK(max_per_pass <= (long)RX_BYTES_PER_PASS, "%s: %ld bytes parsed in one pass", what,
          max_per_pass);
    CHECK(samples == ticks && gaps == 0, "%s: %d ticks, %d samples sent, %d SEQ gaps", what,
          ticks, samples, gaps);
    CHECK(wdt_pets == ticks, "%s: watchdog petted %d times in %d periods", what, wdt_pets, ticks);
    CHECK(sample_ticks_missed == 0, "%s: %d ticks ran within one pass", what, sample_ticks_missed);
}

static void test_random_flood_keeps_sampling(void) { flood(random_byte, 100, "random bytes"); }
static void test_candidate_flood_keeps_sampling(void)
{
    flood(candidate_byte, 100, "sync candidates");
    flood(candidate_byte, 3, "sync candidates, slow parse");
}

static void test_commands_get_through_a_flood(void)
{
    const proto_sample_t *s = NULL;
    int k;
    reset(1);
    enable_and_command(1000);
    flood_byte = random_byte;
    flood_state = 777;
    for (k = 0; k < 100; k++) {  /* 64 bytes of garbage, then a COMMAND, every period */
        flood_left = 64;
        while (flood_left > 0) pass();
        s = command_period((int16_t)(1000 + k));
    }
    CHECK(s && (s->flags & PROTO_FLAG_ENABLED) && !(s->flags & PROTO_FLAG_WATCHDOG_TRIPPED)
          && s->out_mv == mv_of(1099) && amp_on, "flags 0x%02x out_mv %d", s ? s->flags : 0,
          s ? s->out_mv : 0);
}

int main(void)
{
    test_healthy_dac_reports_the_written_output();
    test_dac_nack_trips();
    test_dac_hang_trips();
    test_isolated_dac_failures_do_not_trip();
    test_dead_dac_at_boot();
    test_random_flood_keeps_sampling();
    test_candidate_flood_keeps_sampling();
    test_commands_get_through_a_flood();
    printf("test_device: %d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
