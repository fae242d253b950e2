/* Pendubot serial protocol, portable C (see protocol.h and docs/serial-protocol.md). */
#include "protocol.h"

#include <string.h>

uint16_t proto_crc16(const uint8_t *data, uint16_t n)
{
    uint16_t crc = PROTO_CRC_INIT;
    while (n--) crc = proto_crc16_update(crc, *data++);
    return crc;
}

int8_t proto_payload_len(uint8_t type)
{
    switch (type) {
    case PROTO_T_PING:      return PROTO_LEN_PING;
    case PROTO_T_COMMAND:   return PROTO_LEN_COMMAND;
    case PROTO_T_ENABLE:    return PROTO_LEN_ENABLE;
    case PROTO_T_DISABLE:   return PROTO_LEN_DISABLE;
    case PROTO_T_CONFIGURE: return PROTO_LEN_CONFIGURE;
    case PROTO_T_SAMPLE:    return PROTO_LEN_SAMPLE;
    case PROTO_T_PONG:      return PROTO_LEN_PONG;
    case PROTO_T_ACK:       return PROTO_LEN_ACK;
    case PROTO_T_NAK:       return PROTO_LEN_NAK;
    default:                return -1;
    }
}

uint8_t proto_type_accepted(uint8_t type, uint8_t mask)
{
    if (proto_payload_len(type) < 0) return 0;
    if (type & 0x80u) return (mask & PROTO_ACCEPT_DEVICE_TO_HOST) != 0;
    return (mask & PROTO_ACCEPT_HOST_TO_DEVICE) != 0;
}

/* ---- little-endian helpers (byte shifts: independent of host endianness) ---- */
static inline void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static inline uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static inline uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint8_t finish(uint8_t *out, uint8_t type, uint8_t seq, uint8_t len)
{
    uint16_t crc;
    uint8_t i;
    out[0] = PROTO_SYNC0;
    out[1] = PROTO_SYNC1;
    out[2] = len;
    out[3] = type;
    out[4] = seq;
    crc = PROTO_CRC_INIT;
    for (i = 2; i < (uint8_t)(PROTO_HEADER_SIZE + len); i++) crc = proto_crc16_update(crc, out[i]);
    put16(out + PROTO_HEADER_SIZE + len, crc);
    return (uint8_t)(PROTO_OVERHEAD + len);
}

uint8_t proto_build(uint8_t *out, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len)
{
    if (len > PROTO_MAX_PAYLOAD) return 0;
    if (len) memcpy(out + PROTO_HEADER_SIZE, payload, len);
    return finish(out, type, seq, len);
}

static void pack_sample(uint8_t *p, const proto_sample_t *s)
{
    put32(p + 0, (uint32_t)s->count1);
    put32(p + 4, (uint32_t)s->count2);
    put32(p + 8, s->t_us);
    p[12] = s->flags;
    p[13] = s->cmd_seq;
    put16(p + 14, (uint16_t)s->out_mv);
}

uint8_t proto_encode_sample(uint8_t *out, uint8_t seq, const proto_sample_t *s)
{
    pack_sample(out + PROTO_HEADER_SIZE, s);
    return finish(out, PROTO_T_SAMPLE, seq, PROTO_LEN_SAMPLE);
}

uint8_t proto_encode(uint8_t *out, const proto_msg_t *m)
{
    uint8_t *p = out + PROTO_HEADER_SIZE;
    int8_t len = proto_payload_len(m->type);
    if (len < 0) return 0;
    switch (m->type) {
    case PROTO_T_PING:    put16(p, m->u.ping_nonce); break;
    case PROTO_T_COMMAND: put16(p, (uint16_t)m->u.command_mv); break;
    case PROTO_T_ENABLE:
    case PROTO_T_DISABLE: break;
    case PROTO_T_CONFIGURE:
        put16(p + 0, m->u.configure.sample_rate_hz);
        put16(p + 2, m->u.configure.watchdog_ms);
        put32(p + 4, m->u.configure.cpr1);
        put32(p + 8, m->u.configure.cpr2);
        break;
    case PROTO_T_SAMPLE: pack_sample(p, &m->u.sample); break;
    case PROTO_T_PONG:
        p[0] = m->u.pong.protocol_version;
        p[1] = m->u.pong.fw_major;
        p[2] = m->u.pong.fw_minor;
        p[3] = m->u.pong.fw_patch;
        put16(p + 4, m->u.pong.sample_rate_hz);
        put16(p + 6, m->u.pong.watchdog_ms);
        put32(p + 8, m->u.pong.cpr1);
        put32(p + 12, m->u.pong.cpr2);
        put16(p + 16, m->u.pong.nonce);
        put16(p + 18, m->u.pong.rx_errors);
        break;
    case PROTO_T_ACK: p[0] = m->u.ack.acked_type; p[1] = m->u.ack.acked_seq; break;
    case PROTO_T_NAK:
        p[0] = m->u.nak.rejected_type; p[1] = m->u.nak.rejected_seq; p[2] = m->u.nak.code;
        break;
    default: return 0;
    }
    return finish(out, m->type, m->seq, (uint8_t)len);
}

int8_t proto_decode_payload(uint8_t type, uint8_t seq, const uint8_t *p, uint8_t len, proto_msg_t *m)
{
    int8_t want = proto_payload_len(type);
    if (want < 0) return -1;
    if ((uint8_t)want != len) return -2;
    m->type = type;
    m->seq = seq;
    switch (type) {
    case PROTO_T_PING:    m->u.ping_nonce = get16(p); break;
    case PROTO_T_COMMAND: m->u.command_mv = (int16_t)get16(p); break;
    case PROTO_T_ENABLE:
    case PROTO_T_DISABLE: break;
    case PROTO_T_CONFIGURE:
        m->u.configure.sample_rate_hz = get16(p + 0);
        m->u.configure.watchdog_ms = get16(p + 2);
        m->u.configure.cpr1 = get32(p + 4);
        m->u.configure.cpr2 = get32(p + 8);
        break;
    case PROTO_T_SAMPLE:
        m->u.sample.count1 = (int32_t)get32(p + 0);
        m->u.sample.count2 = (int32_t)get32(p + 4);
        m->u.sample.t_us = get32(p + 8);
        m->u.sample.flags = p[12];
        m->u.sample.cmd_seq = p[13];
        m->u.sample.out_mv = (int16_t)get16(p + 14);
        break;
    case PROTO_T_PONG:
        m->u.pong.protocol_version = p[0];
        m->u.pong.fw_major = p[1];
        m->u.pong.fw_minor = p[2];
        m->u.pong.fw_patch = p[3];
        m->u.pong.sample_rate_hz = get16(p + 4);
        m->u.pong.watchdog_ms = get16(p + 6);
        m->u.pong.cpr1 = get32(p + 8);
        m->u.pong.cpr2 = get32(p + 12);
        m->u.pong.nonce = get16(p + 16);
        m->u.pong.rx_errors = get16(p + 18);
        break;
    case PROTO_T_ACK: m->u.ack.acked_type = p[0]; m->u.ack.acked_seq = p[1]; break;
    case PROTO_T_NAK:
        m->u.nak.rejected_type = p[0]; m->u.nak.rejected_seq = p[1]; m->u.nak.code = p[2];
        break;
    default: return -1;
    }
    return 0;
}

/* ---------------------------------- parser ---------------------------------- */
static inline void sat_inc(uint16_t *c) { if (*c != 0xFFFFu) (*c)++; }

void proto_parser_init(proto_parser_t *p, uint8_t accept_mask)
{
    memset(p, 0, sizeof *p);
    p->accept = accept_mask;
}

void proto_parser_push(proto_parser_t *p, uint8_t byte)
{
    if (p->n >= PROTO_MAX_FRAME) {
        /* caller did not poll: cannot happen when poll() runs after every push */
        memmove(p->buf, p->buf + 1, (uint8_t)(p->n - 1));
        p->n--;
        sat_inc(&p->skipped);
    }
    p->buf[p->n++] = byte;
}

static void drop(proto_parser_t *p, uint8_t k)
{
    if (k >= p->n) { p->n = 0; return; }
    memmove(p->buf, p->buf + k, (uint8_t)(p->n - k));
    p->n = (uint8_t)(p->n - k);
}

uint8_t proto_parser_poll(proto_parser_t *p, proto_msg_t *out)
{
    for (;;) {
        uint8_t len, need, i;
        uint16_t crc;
        if (p->n == 0) return PROTO_EV_NONE;
        if (p->buf[0] != PROTO_SYNC0) { drop(p, 1); sat_inc(&p->skipped); continue; }
        if (p->n < 2) return PROTO_EV_NONE;
        if (p->buf[1] != PROTO_SYNC1) { drop(p, 1); sat_inc(&p->skipped); continue; }
        if (p->n < 3) return PROTO_EV_NONE;
        len = p->buf[2];
        if (len > PROTO_MAX_PAYLOAD) { drop(p, 1); sat_inc(&p->err_length); return PROTO_EV_ERR_LENGTH; }
        need = (uint8_t)(PROTO_OVERHEAD + len);
        if (p->n < need) return PROTO_EV_NONE;
        crc = PROTO_CRC_INIT;
        for (i = 2; i < (uint8_t)(need - 2); i++) crc = proto_crc16_update(crc, p->buf[i]);
        if (crc != get16(p->buf + need - 2)) {
            uint8_t trunc = 0;
            for (i = 2; (uint8_t)(i + 1) < need; i++)
                if (p->buf[i] == PROTO_SYNC0 && p->buf[i + 1] == PROTO_SYNC1) { trunc = 1; break; }
            drop(p, 1);
            if (trunc) { sat_inc(&p->err_truncated); return PROTO_EV_ERR_TRUNCATED; }
            sat_inc(&p->err_crc);
            return PROTO_EV_ERR_CRC;
        }
        {
            uint8_t type = p->buf[3];
            int8_t want = proto_payload_len(type);
            if (want < 0 || !proto_type_accepted(type, p->accept)) {
                drop(p, need); sat_inc(&p->err_type); return PROTO_EV_ERR_TYPE;
            }
            if ((uint8_t)want != len) { drop(p, need); sat_inc(&p->err_length); return PROTO_EV_ERR_LENGTH; }
            proto_decode_payload(type, p->buf[4], p->buf + PROTO_HEADER_SIZE, len, out);
            drop(p, need);
            p->frames_ok++;
            return PROTO_EV_FRAME;
        }
    }
}

uint8_t proto_parser_flush(proto_parser_t *p)
{
    if (!p->n) return 0;
    if (p->buf[0] == PROTO_SYNC0) sat_inc(&p->err_truncated);
    else sat_inc(&p->skipped);
    drop(p, 1);
    return 1;
}

/* ------------------------------ output scaling ------------------------------ */
uint16_t proto_mv_to_dac(int16_t mv, uint8_t *saturated)
{
    int32_t num = (int32_t)mv * 128;
    int32_t q = num >= 0 ? (num + 312) / 625 : -((-num + 312) / 625);
    int32_t code = (int32_t)PROTO_DAC_ZERO_CODE + q;
    if (code > (int32_t)PROTO_DAC_MAX_CODE) code = PROTO_DAC_MAX_CODE;
    else if (code < 0) code = 0;
    if (saturated) *saturated = (uint8_t)(mv > PROTO_VOUT_LIMIT_MV || mv < -PROTO_VOUT_LIMIT_MV);
    return (uint16_t)code;
}

int16_t proto_dac_to_mv(uint16_t code)
{
    int32_t num = ((int32_t)code - (int32_t)PROTO_DAC_ZERO_CODE) * 625;
    return (int16_t)(num >= 0 ? (num + 64) / 128 : -((-num + 64) / 128));
}

uint8_t proto_configure_valid(const proto_configure_t *c)
{
    uint16_t r = c->sample_rate_hz;
    if (r < PROTO_RATE_MIN_HZ || r > PROTO_RATE_MAX_HZ) return 0;
    if (1000000UL % r) return 0;
    if (c->watchdog_ms < PROTO_WATCHDOG_MIN_MS || c->watchdog_ms > PROTO_WATCHDOG_MAX_MS) return 0;
    if (c->cpr1 == 0 || c->cpr2 == 0) return 0;
    return 1;
}
