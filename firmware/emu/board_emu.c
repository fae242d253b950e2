/*
 * The emulated board: the firmware image (build/pendubot.elf) on simavr's ATmega2560 at
 * 16 MHz with the shield of src/board.h around it (docs/firmware-emulator.md):
 *   two HCTL-2032 decoders on PORTA (data) / PORTC (control), an MCP4725 at 0x60 on the
 *   TWI, the amplifier enable on PG0, the 12 V supply on ADC0 (divider 1/4), USART0 on a
 *   pseudo-terminal (the driver opens it, as it opens /dev/ttyACM0).
 * The arm is not here: the plant is a process on stdin/stdout (pendubot_sim.emulated_board,
 * pendubot_model's integrator), stepped on the emulated clock (one model of the physics):
 *   out  "P <pty path>"                     once, when the pty is open
 *   out  "U <cycle> <dac code> <amp on>"   from this cycle on the amplifier sees this
 *   out  "Q <cycle>"                        the decoders latch: where is the arm?
 *   in   "C <count1> <count2> <supply mV> <dac nak> <dac hang> <timer stop>"  the answer
 *        to Q: encoder counts (x4, since start), and the injected conditions from now on
 *        (timer stop: the sample timer's interrupt is switched off once, a dead timer)
 *   out  "R <cycle>"                        the MCU was reset (its watchdog)
 *   out  "I <n> <max> <median> <max own> <median own> <lag us> <max lag us> <tx> <rx>"
 *        once a second: the sample ISR's cycles (with and without the interrupts nested in
 *        it), how far the emulated clock is (and was at most) behind the wall clock, and
 *        the bytes the UART sent and received since power-up
 * Pacing: the emulated clock is held back to the wall clock (--no-pace: as fast as it runs).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define F_CPU        16000000u
#define POLL_CYCLES  1600u      /* pty and pacing every 100 us of emulated time */
#define SAME_LATCH   1600u      /* the two axes' latches of one sample share a plant query */
#define MCP4725_ADDR 0x60u
#define ISR_VECTOR   (17u * 4u) /* TIMER1_COMPA: byte address of its vector */
#define N_VECTORS    57u

/* ATmega2560 data addresses */
#define A_PINA   0x20u
#define A_DDRG   0x33u
#define A_PORTG  0x34u
#define A_SPL    0x5du
#define A_SPH    0x5eu
#define A_UCSR0A 0xc0u
#define A_UBRR0L 0xc4u
#define A_TWCR   0xbcu
#define A_TWDR   0xbbu
#define A_TIMSK1 0x6fu

static avr_t *avr;
static avr_twi_t *twi;
static avr_uart_t *uart0;
static int pty_fd = -1;
static FILE *plant;  /* the plant pipe: stdout, kept apart from what simavr prints */
static int pace = 1;

/* ---- the plant process ------------------------------------------------------------ */
static struct {
    avr_cycle_count_t at;
    long long count[2];
    int valid;
} latch;
static int supply_mv = 12000, dac_nak, dac_hang, timer_stop;
static int dac_code = 2048, amp_on = -1, sent_code = -1;

static void die(const char *what)
{
    fprintf(stderr, "pendubot_emu: %s\n", what);
    exit(1);
}

static void supply_to_adc(void)
{
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0),
                  (uint32_t)(supply_mv / 4));  /* 30k/10k divider */
}

static void plant_query(void)
{
    char line[160];
    int mv, stop = 0;
    if (latch.valid && avr->cycle - latch.at < SAME_LATCH) return;
    fprintf(plant, "Q %llu\n", (unsigned long long)avr->cycle);
    fflush(plant);
    if (!fgets(line, sizeof line, stdin)) exit(0);  /* the plant is gone: so are we */
    if (sscanf(line, "C %lld %lld %d %d %d %d", &latch.count[0], &latch.count[1], &mv,
               &dac_nak, &dac_hang, &stop) != 6)
        die("bad answer from the plant");
    if (stop && !timer_stop) avr->data[A_TIMSK1] &= (uint8_t)~(1u << 1);  /* OCIE1A */
    timer_stop = stop;
    latch.at = avr->cycle;
    latch.valid = 1;
    if (mv != supply_mv) { supply_mv = mv; supply_to_adc(); }
}

static void output_update(void)
{
    int on = (avr->data[A_DDRG] & 1u) && (avr->data[A_PORTG] & 1u);  /* pull-down when input */
    if (on == amp_on && dac_code == sent_code) return;
    amp_on = on;
    sent_code = dac_code;
    fprintf(plant, "U %llu %d %d\n", (unsigned long long)avr->cycle, dac_code, on);
    fflush(plant);
}

/* ---- HCTL-2032 x2 ----------------------------------------------------------------- */
enum { OE = 0, SEL1, SEL2, XY, EN1, EN2, RSTX, RSTY };
static struct {
    uint32_t latched;
    int inhibit;
    long long zero;  /* plant count at the last /RST */
} axis[2];
static uint8_t ctrl = 0xff;

static int bit(uint8_t v, int b) { return (v >> b) & 1; }

static uint32_t counter(int a)
{
    /* EN1 EN2: 1 0 = 4x, 0 1 = 2x, 1 1 = 1x (the plant's counts are 4x); 0 0 is illegal,
     * taken as 4x */
    static const long long div[4] = {1, 1, 2, 4};
    long long n = latch.count[a] - axis[a].zero, d = div[bit(ctrl, EN1) | (bit(ctrl, EN2) << 1)];
    return (uint32_t)(n >= 0 ? n / d : -((-n + d - 1) / d));
}

static void hctl_ctrl(avr_irq_t *irq, uint32_t v, void *param)
{
    uint8_t old = ctrl, now = (uint8_t)v;
    int a = bit(now, XY);
    (void)irq; (void)param;
    ctrl = now;
    for (int k = 0; k < 2; k++) {
        int rst = k ? RSTY : RSTX;
        if (bit(old, rst) && !bit(now, rst)) {
            plant_query();
            axis[k].zero = latch.count[k];
            axis[k].inhibit = 0;
        }
    }
    if (bit(old, OE) && !bit(now, OE) && !axis[a].inhibit) {
        /* /OE falling: the output latch takes the counter and is inhibited; the counter
         * itself keeps counting */
        plant_query();
        axis[a].latched = counter(a);
        axis[a].inhibit = 1;
    }
    if (!bit(old, OE) && bit(now, OE) && bit(now, SEL1) && !bit(now, SEL2))
        axis[a].inhibit = 0;  /* /OE rising with the LSB selected releases the inhibit */
    if (!bit(now, OE)) {
        /* SEL1 SEL2: 0 1 = D4 (MSB), 1 1 = D3, 0 0 = D2, 1 0 = D1 (LSB) */
        static const int shift[4] = {8, 0, 24, 16};
        int sel = bit(now, SEL1) | (bit(now, SEL2) << 1);
        avr->data[A_PINA] = (uint8_t)(axis[a].latched >> shift[sel]);
    } else {
        avr->data[A_PINA] = 0xff;  /* bus released */
    }
}

/* ---- MCP4725 at 0x60, fast-write mode ----------------------------------------------- */
static struct { int addressed, n; uint8_t hi; } dac;

static void twi_ack(uint8_t addr)
{
    avr_raise_irq(twi->io.irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, addr, 1));
}

static void mcp4725_bus(avr_irq_t *irq, uint32_t v, void *param)
{
    avr_twi_msg_irq_t m;
    (void)irq; (void)param;
    m.u.v = v;
    if (m.u.twi.msg & TWI_COND_STOP) { dac.addressed = 0; return; }
    if (m.u.twi.msg & TWI_COND_START) {
        dac.addressed = (m.u.twi.addr >> 1) == MCP4725_ADDR && !(m.u.twi.addr & 1)
                        && !dac_nak && !dac_hang;
        dac.n = 0;
        if (dac.addressed) twi_ack(m.u.twi.addr);
        return;
    }
    if ((m.u.twi.msg & TWI_COND_WRITE) && dac.addressed && !dac_nak) {
        twi_ack(m.u.twi.addr);
        if ((dac.n++ & 1) == 0) {
            dac.hi = m.u.twi.data;
        } else if ((dac.hi & 0xc0u) == 0) {  /* C2 C1 = 00: fast mode; PD1 PD0 in bits 5:4 */
            /* powered down, the output is pulled to ground: 0 V, -10 V after the stage */
            dac_code = (dac.hi & 0x30u) ? 0 : ((dac.hi & 0x0fu) << 8) | m.u.twi.data;
            output_update();
        }
    }
}

/* simavr 1.6 takes TWDR written before the SLA+W's TWINT for a data byte and answers the
 * address with TW_MT_DATA_ACK (0x28) instead of TW_MT_SLA_ACK (0x18): the address byte is
 * not data. */
static void twdr_written(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)a; (void)addr; (void)v; (void)param;
    if ((twi->state & TWI_COND_START) && !(twi->state & TWI_COND_ADDR))
        twi->state &= (uint8_t)~TWI_COND_WRITE;
}

/* simavr 1.6 keeps TWINT set when a 1 is written to it (its flag is "sticky"), so polling
 * for TWINT (the firmware's start-up write) would not wait: writing 1 clears it.
 * A hung bus (SCL held low): nothing the TWI starts ever completes, so TWINT never rises. */
static void twcr_written(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    avr_cycle_timer_slot_p s;
    (void)param;
    if (v & 0x80u) a->data[addr] &= 0x7fu;
    if (!dac_hang) return;
    for (s = a->cycle_timers.timer; s; s = s->next)
        if (s->param == twi) { avr_cycle_timer_cancel(a, s->timer, twi); return; }
}

/* ---- USART0 on a pty ---------------------------------------------------------------- */
static int uart_xon = 1;
static uint8_t rx[4096];
static size_t rx_n, rx_done;
static uint8_t tx[8192];
static size_t tx_n;
static unsigned long long tx_total, rx_total;  /* bytes on the UART each way */

static void uart_out(avr_irq_t *irq, uint32_t v, void *param)
{
    (void)irq; (void)param;
    tx_total++;
    if (tx_n < sizeof tx) tx[tx_n++] = (uint8_t)v;  /* else: nobody reads the pty */
}

/* the UART's receive FIFO is full (XOFF 1) or has room again (XON 1) */
static void uart_flow(avr_irq_t *irq, uint32_t v, void *param)
{
    (void)irq;
    if (param) { if (v) uart_xon = 1; }
    else uart_xon = !v;
}

/* simavr 1.6 computes the byte time when UBRR0L is written (before U2X0 is set, so at half
 * the rate) and counts a parity bit that 8N1 lacks: 1 Mbit/s 8N1 is 160 cycles a byte. */
static void baud_written(avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    uint32_t ubrr = a->data[A_UBRR0L] + 1u;
    int u2x = (a->data[A_UCSR0A] >> 1) & 1;
    (void)addr; (void)v; (void)param;
    uart0->cycles_per_byte = ubrr * 8u * (u2x ? 1u : 2u) * 10u;
}

static void pty_poll(void)
{
    ssize_t n;
    if (tx_n) {
        n = write(pty_fd, tx, tx_n);
        if (n > 0) { memmove(tx, tx + n, tx_n - (size_t)n); tx_n -= (size_t)n; }
        else if (n < 0 && errno != EAGAIN) tx_n = 0;  /* EIO: no host has it open */
    }
    if (rx_done == rx_n) {
        rx_n = rx_done = 0;
        n = read(pty_fd, rx, sizeof rx);
        if (n > 0) rx_n = (size_t)n;
    }
    while (uart_xon && rx_done < rx_n) {
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                      rx[rx_done++]);
        rx_total++;
    }
}

static const char *pty_link;
static char pty_name[128];

static void link_remove(void)
{
    char target[128];
    ssize_t n = pty_link ? readlink(pty_link, target, sizeof target - 1) : -1;
    if (n > 0) {
        target[n] = 0;
        if (!strcmp(target, pty_name)) unlink(pty_link);
    }
}

static void on_signal(int s) { (void)s; exit(0); }

static void pty_open(const char *link)
{
    int slave;
    char *name = pty_name;
    struct termios t;
    if (openpty(&pty_fd, &slave, name, NULL, NULL) < 0) die("openpty failed");
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    fcntl(pty_fd, F_SETFL, O_NONBLOCK);
    /* the slave stays open here: without it the master reads EIO until a host opens it */
    if (link) {
        char tmp[512];
        snprintf(tmp, sizeof tmp, "%s.%d.tmp", link, (int)getpid());
        unlink(tmp);
        if (symlink(name, tmp) < 0 || rename(tmp, link) < 0) die("cannot make the pty link");
        pty_link = link;
        atexit(link_remove);
    }
    fprintf(plant, "P %s\n", name);
    fflush(plant);
}

/* ---- pacing and the sample ISR's cycles -------------------------------------------- */
static struct timespec t0;
static avr_cycle_count_t c0;
static long long lag_ns, lag_max_ns;  /* how far the emulated clock is behind the wall clock */

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - t0.tv_sec) * 1000000000LL + (t.tv_nsec - t0.tv_nsec);
}

static uint32_t hist[4096], hist_own[4096], isr_n;  /* cycles of the sample ISR, clamped */
static avr_cycle_count_t isr_max, own_max;
static struct {
    int active, nested;
    avr_cycle_count_t start, nested_start, nested_total;
    uint32_t ret_pc, ret_sp, nested_pc, nested_sp;
} isr;

static uint16_t sp(void) { return (uint16_t)(avr->data[A_SPL] | (avr->data[A_SPH] << 8)); }

static uint32_t ret_pc_on_stack(void)
{
    uint16_t s = sp();  /* 3-byte return address, big-endian, above SP */
    return ((uint32_t)avr->data[s + 1] << 17) | ((uint32_t)avr->data[s + 2] << 9)
           | ((uint32_t)avr->data[s + 3] << 1);
}

static void isr_probe(void)
{
    uint32_t pc = avr->pc;
    if (!isr.active) {
        if (pc == ISR_VECTOR) {
            isr.active = 1;
            isr.start = avr->cycle;
            isr.ret_pc = ret_pc_on_stack();
            isr.ret_sp = sp() + 3u;
            isr.nested_total = 0;
        }
        return;
    }
    if (isr.nested) {
        if (pc == isr.nested_pc && sp() == isr.nested_sp) {
            isr.nested = 0;
            isr.nested_total += avr->cycle - isr.nested_start;
        }
    } else if (pc < N_VECTORS * 4u && (pc & 3u) == 0) {
        isr.nested = 1;  /* an RX or TWI interrupt inside the sample ISR (after its sei) */
        isr.nested_start = avr->cycle;
        isr.nested_pc = ret_pc_on_stack();
        isr.nested_sp = sp() + 3u;
    } else if (pc == isr.ret_pc && sp() == isr.ret_sp) {
        avr_cycle_count_t all = avr->cycle - isr.start;
        avr_cycle_count_t own = all - isr.nested_total;
        hist[all < 4095 ? all : 4095]++;
        hist_own[own < 4095 ? own : 4095]++;
        if (all > isr_max) isr_max = all;
        if (own > own_max) own_max = own;
        isr_n++;
        isr.active = 0;
    }
}

static int median(const uint32_t *h, uint32_t n)
{
    uint32_t acc = 0;
    for (int i = 0; i < 4096; i++) if ((acc += h[i]) > n / 2) return i;
    return 4095;
}

static void isr_report(void)
{
    if (!isr_n) return;
    fprintf(plant, "I %u %llu %d %llu %d %lld %lld %llu %llu\n", isr_n,
            (unsigned long long)isr_max, median(hist, isr_n), (unsigned long long)own_max,
            median(hist_own, isr_n), lag_ns / 1000, lag_max_ns / 1000, tx_total, rx_total);
    fflush(plant);
}

static avr_cycle_count_t poll_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    static avr_cycle_count_t next_report;
    (void)param;
    pty_poll();
    if (pace) {
        /* held to the wall clock; behind it, it runs flat out until it has caught up: a
         * board's crystal loses no time, and the driver's stamps rely on that (device
         * time + the least offset seen) */
        long long emu = (long long)((a->cycle - c0) * 1000000000ULL / F_CPU);
        long long ahead = emu - now_ns();
        lag_ns = ahead < 0 ? -ahead : 0;
        if (lag_ns > lag_max_ns) lag_max_ns = lag_ns;
        if (ahead > 200000) {
            struct timespec d = {0, ahead};
            nanosleep(&d, NULL);
        }
    }
    if (a->cycle >= next_report) { isr_report(); next_report = a->cycle + F_CPU; }
    return when + POLL_CYCLES;
}

/* ---- wiring -------------------------------------------------------------------------- */
static void *find_io(const char *kind, char name)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next) {
        if (strcmp(io->kind, kind)) continue;
        if (!strcmp(kind, "twi")) return io;
        if (!strcmp(kind, "uart") && ((avr_uart_t *)io)->name == name) return io;
    }
    die("simavr lacks a part this board needs");
    return NULL;
}

static void notify(uint32_t ctl, int irq, avr_irq_notify_t fn, void *param)
{
    avr_irq_register_notify(avr_io_getirq(avr, ctl, irq), fn, param);
}

/* A reset (the AVR watchdog's) cancels every cycle timer and clears the I/O registers:
 * poll the pty again, and the enable pin is an input now. */
static void (*core_reset)(avr_t *);

static void board_reset(avr_t *a)
{
    if (core_reset) core_reset(a);
    avr_cycle_timer_register(a, POLL_CYCLES, poll_timer, NULL);
    uart_xon = 1;
    isr.active = isr.nested = 0;
    fprintf(plant, "R %llu\n", (unsigned long long)a->cycle);
    fflush(plant);
    output_update();
}

static void amp_pin(avr_irq_t *irq, uint32_t v, void *param)
{
    (void)irq; (void)v; (void)param;
    output_update();
}

int main(int argc, char **argv)
{
    const char *elf = NULL, *link = NULL;
    elf_firmware_t fw;
    static int on = 1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--elf") && i + 1 < argc) elf = argv[++i];
        else if (!strcmp(argv[i], "--link") && i + 1 < argc) link = argv[++i];
        else if (!strcmp(argv[i], "--no-pace")) pace = 0;
        else { fprintf(stderr, "usage: %s --elf FIRMWARE.elf [--link PATH] [--no-pace]\n",
                       argv[0]); return 2; }
    }
    if (!elf) die("--elf FIRMWARE.elf is required");
    plant = fdopen(dup(1), "w");
    dup2(2, 1);
    if (!plant) die("no plant pipe on stdout");
    signal(SIGPIPE, SIG_IGN);
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) die("cannot read the firmware elf");
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) die("simavr has no atmega2560");
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->vcc = avr->avcc = avr->aref = 5000;
    avr->log = LOG_WARNING;

    twi = find_io("twi", 0);
    uart0 = find_io("uart", '0');
    /* no usleep on an idle UCSR0A, no echo of the frames on the console */
    uart0->flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    notify(AVR_IOCTL_IOPORT_GETIRQ('C'), IOPORT_IRQ_REG_PORT, hctl_ctrl, NULL);
    notify(AVR_IOCTL_IOPORT_GETIRQ('G'), IOPORT_IRQ_REG_PORT, amp_pin, NULL);
    notify(AVR_IOCTL_IOPORT_GETIRQ('G'), IOPORT_IRQ_DIRECTION_ALL, amp_pin, NULL);
    notify(AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT, mcp4725_bus, NULL);
    notify(AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT, uart_out, NULL);
    notify(AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON, uart_flow, &on);
    notify(AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF, uart_flow, NULL);
    avr_register_io_write(avr, A_TWDR, twdr_written, NULL);
    avr_register_io_write(avr, A_TWCR, twcr_written, NULL);
    avr_register_io_write(avr, A_UBRR0L, baud_written, NULL);
    avr_register_io_write(avr, A_UCSR0A, baud_written, NULL);

    pty_open(link);
    plant_query();  /* the supply before the first conversion */
    supply_to_adc();
    output_update();
    clock_gettime(CLOCK_MONOTONIC, &t0);
    c0 = avr->cycle;
    avr_cycle_timer_register(avr, POLL_CYCLES, poll_timer, NULL);
    core_reset = avr->reset;
    avr->reset = board_reset;
    for (;;) {
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) die("the MCU stopped");
        isr_probe();
    }
}
