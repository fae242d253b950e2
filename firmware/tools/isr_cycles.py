#!/usr/bin/env python3
"""Worst-case cycle count of an AVR function (an ISR) from `avr-objdump -d` output.

    python3 tools/isr_cycles.py build/pendubot.lst __vector_17 [--period-us 800]

Method: parse the function's instructions, build the control-flow graph (conditional
branches and skips have both successors, rjmp/jmp one, ret/reti none), follow call/rcall
into the callee recursively, and take the longest path with the ATmega2560 cycle table
(3-byte PC: call 5, rcall 4, ret/reti 5, push/pop/ld/st/lds/sts 2, jmp 3, lpm 3, taken
branch 2, skips 1/2/3).  The 8-cycle interrupt response (5 to push the 3-byte PC and
vector, 3 for the jmp in the vector table) is added for ISRs.  A cycle in the graph (a
loop) has no static bound and is reported as an error.  Not modelled: waiting for other
interrupts (the sample ISR re-enables interrupts after reading the encoders; the
figure "before sei" is the part that delays the USART RX interrupt).
"""
import argparse
import re
import sys

CYC = {
    # 2 cycles
    "adiw": 2, "sbiw": 2, "mul": 2, "muls": 2, "mulsu": 2, "fmul": 2, "fmuls": 2,
    "fmulsu": 2, "ld": 2, "ldd": 2, "st": 2, "std": 2, "lds": 2, "sts": 2, "push": 2,
    "pop": 2, "rjmp": 2, "ijmp": 2, "eijmp": 2, "sbi": 2, "cbi": 2,
    "lpm": 3, "elpm": 3, "spm": 4, "jmp": 3,
    "rcall": 4, "call": 5, "icall": 4, "eicall": 4, "ret": 5, "reti": 5,
}
BRANCHES = {"breq", "brne", "brcs", "brcc", "brlo", "brsh", "brmi", "brpl", "brge", "brlt",
            "brhs", "brhc", "brts", "brtc", "brvs", "brvc", "brie", "brid", "brbs", "brbc"}
SKIPS = {"cpse", "sbrc", "sbrs", "sbic", "sbis"}
ISR_ENTRY = 8

LINE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{2} )+)\s*(\S+)\s*(.*)$")
SYM = re.compile(r"^([0-9a-f]+) <([^>]+)>:")


def parse(path):
    funcs, cur = {}, None
    insns = {}
    for line in open(path):
        m = SYM.match(line)
        if m:
            cur = m.group(2)
            funcs[cur] = int(m.group(1), 16)
            continue
        m = LINE.match(line)
        if m and cur:
            addr = int(m.group(1), 16)
            size = len(m.group(2).split())
            insns[addr] = (m.group(3), m.group(4), size, cur)
    return funcs, insns


def target(ops):
    m = re.search(r";\s*0x([0-9a-f]+)", ops)
    if m:
        return int(m.group(1), 16)
    m = re.match(r"0x([0-9a-f]+)", ops)
    return int(m.group(1), 16) if m else None


def worst(funcs, insns, name, memo_fn=None, stack=()):
    memo_fn = {} if memo_fn is None else memo_fn
    if name in memo_fn:
        return memo_fn[name]
    if name in stack:
        raise SystemExit(f"recursion through {name}")
    start = funcs[name]
    memo, onpath = {}, set()
    mark = {}

    def longest(a):
        if a in memo:
            return memo[a]
        if a in onpath:
            raise SystemExit(f"{name}: loop at 0x{a:x}: no static bound")
        if a not in insns:
            raise SystemExit(f"{name}: falls off to 0x{a:x}")
        onpath.add(a)
        mn, ops, size, _ = insns[a]
        nxt = a + size
        if mn in ("ret", "reti"):
            r = (CYC[mn], [])
        elif mn in BRANCHES:
            t = target(ops)
            r = max(((1 + longest(nxt)[0]), nxt), ((2 + longest(t)[0]), t))
            r = (r[0], [r[1]])
        elif mn in SKIPS:
            n2 = nxt + insns[nxt][2]
            alts = [(1 + longest(nxt)[0], nxt), (1 + insns[nxt][2] + longest(n2)[0], n2)]
            best = max(alts)
            r = (best[0], [best[1]])
        elif mn in ("rjmp", "jmp"):
            t = target(ops)
            r = (CYC[mn] + longest(t)[0], [t])
        elif mn in ("call", "rcall"):
            t = target(ops)
            callee = next(n for n, s in funcs.items() if s == t)
            c = worst(funcs, insns, callee, memo_fn, stack + (name,))
            r = (CYC[mn] + c + longest(nxt)[0], [nxt])
        elif mn in ("icall", "eicall", "ijmp", "eijmp"):
            raise SystemExit(f"{name}: indirect jump/call at 0x{a:x}: no static bound")
        else:
            r = (CYC.get(mn, 1) + longest(nxt)[0], [nxt])
        onpath.discard(a)
        memo[a] = r
        mark[a] = mn
        return r

    sys.setrecursionlimit(100000)
    total = longest(start)[0]
    memo_fn[name] = total
    worst.last = (memo, start)
    return total


def cycles_to(funcs, insns, name, mnemonic):
    """Longest path from the entry to the first `mnemonic` (e.g. sei) on the worst path."""
    total = worst(funcs, insns, name)
    memo, start = worst.last
    a, acc = start, 0
    while True:
        mn, ops, size, _ = insns[a]
        if mn == mnemonic:
            return acc
        if mn in ("ret", "reti"):
            return None
        step, nxts = memo[a]
        succ = nxts[0]
        acc += step - memo[succ][0]
        a = succ
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("listing")
    ap.add_argument("function")
    ap.add_argument("--period-us", type=float, default=None)
    ap.add_argument("--f-cpu", type=float, default=16e6)
    a = ap.parse_args()
    funcs, insns = parse(a.listing)
    if a.function not in funcs:
        raise SystemExit(f"{a.function} not in {a.listing}")
    body = worst(funcs, insns, a.function)
    entry = ISR_ENTRY if a.function.startswith("__vector") else 0
    total = body + entry
    n_insn = sum(1 for v in insns.values() if v[3] == a.function)
    us = total / a.f_cpu * 1e6
    print(f"{a.function}: {n_insn} instructions, worst-case {total} cycles "
          f"({body} body + {entry} interrupt response) = {us:.2f} us at {a.f_cpu/1e6:.0f} MHz")
    pre = cycles_to(funcs, insns, a.function, "sei")
    if pre is not None:
        print(f"  interrupts masked for {pre + entry} cycles "
              f"({(pre + entry) / a.f_cpu * 1e6:.2f} us) before sei")
    if a.period_us:
        print(f"  = {100 * us / a.period_us:.1f} % of a {a.period_us:g} us sample period")
    for other in ("__vector_25", "__vector_26", "__vector_39"):  # USART0 RX, UDRE, TWI
        if other in funcs and other != a.function:
            c = worst(funcs, insns, other) + ISR_ENTRY
            print(f"  {other}: worst-case {c} cycles ({c / a.f_cpu * 1e6:.2f} us)")


if __name__ == "__main__":
    main()
