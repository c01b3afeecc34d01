#!/usr/bin/env python3
"""Cycle estimate of the traced polls, from a QEMU instruction trace.

QEMU does not model cycles. This replays the exact instruction stream
(qemu -singlestep -d exec,nochain: one line per executed instruction) and
prices each instruction with the Cortex-M3 timings of the ARM Technical
Reference Manual (r2p0, table 18-1), once for memory without wait states and
once with the SAM3X8E's flash at 84 MHz (FWS = 4: 5 cycles per 128-bit
line, see README for the buffer model). Prints the cycles-per-instruction
of both, which run.sh uses instead of an assumed CPI.

Usage: cycle_model.py ELF TRACE_LOG [--profile OUT]

--profile OUT also writes the traced instructions and modelled cycles per
function (self time, not including callees) to OUT.
"""

import re
import subprocess
import sys
from collections import Counter

WAIT_STATES = 4  # SAM3X8E at 84 MHz: FWS = 4
LINE = 16  # EEFC reads 128 bits at a time
FLASH_END = 0x20000000  # code and constants below this are in flash

INSN_RE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4}\s?)+)\s+(\S+)\s*(.*)$")


def disassemble(elf):
    out = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", elf], capture_output=True,
                         text=True, check=True).stdout
    raw = subprocess.run(["arm-none-eabi-objdump", "-d", elf], capture_output=True, text=True,
                         check=True).stdout
    insns = {}
    for line in raw.splitlines():
        m = INSN_RE.match(line)
        if not m:
            continue
        addr = int(m.group(1), 16)
        size = 2 * len(m.group(2).split())
        insns[addr] = (size, m.group(3).lower(), m.group(4).lower())
    symbols = {}
    owner = {}  # instruction address -> function name
    current = None
    for line in out.splitlines():
        m = re.match(r"^([0-9a-f]+) <([^>]+)>:", line)
        if m:
            symbols[m.group(2)] = int(m.group(1), 16)
            current = m.group(2)
            continue
        m = re.match(r"^\s*([0-9a-f]+):", line)
        if m and current is not None:
            owner[int(m.group(1), 16)] = current
    return insns, symbols, owner


def reg_count(operands):
    body = operands[operands.find("{") + 1:operands.find("}")]
    n = 0
    for part in body.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(b.strip()[1:]) - int(a.strip()[1:]) + 1
        elif part:
            n += 1
    return n, "pc" in body


def base_cycles(mnemonic, operands, taken, prev_was_ls):
    """Cycles without wait states, Cortex-M3 TRM table 18-1."""
    m = mnemonic.split(".")[0]
    is_ls_single = re.match(r"^(ldr|str)(b|h|sb|sh|ex|exb|exh)?(eq|ne|cs|cc|mi|pl|hi|ls|ge|lt|gt|le|hs|lo)?$", m)
    if m.startswith(("push", "pop", "ldm", "stm")):
        n, has_pc = reg_count(operands)
        return 1 + n + (2 if has_pc else 0), False
    if m.startswith(("ldrd", "strd")):
        return 3, False
    if is_ls_single:
        writes_pc = operands.startswith("pc")
        cycles = 1 if prev_was_ls else 2  # neighbouring loads/stores pipeline
        return cycles + (2 if writes_pc else 0), True
    if m in ("umull", "smull", "umlal", "smlal"):
        return 4, False  # 3-5 with early termination
    if m in ("tbb", "tbh"):
        return 4, True  # load + refill
    if m in ("udiv", "sdiv"):
        return 7, False  # 2-12
    if m in ("mla", "mls"):
        return 2, False
    if m.startswith(("b", "cb")) and m not in ("bic", "bics", "bfi", "bfc") or m.startswith(("bl", "bx")):
        return (3 if taken else 1), False  # 1 + pipeline refill (2) when taken
    if taken:  # any other write to pc (mov pc, add pc)
        return 3, False
    return 1, False


def main():
    elf, log = sys.argv[1], sys.argv[2]
    profile_out = sys.argv[4] if len(sys.argv) > 4 and sys.argv[3] == "--profile" else None
    insns, symbols, owner = disassemble(elf)
    per_fn_insns = Counter()
    per_fn_cycles = Counter()
    # The same with libgcc's routines (__aeabi_*, __addsf3, ...) charged to
    # the function that called them: where the soft-float work comes from.
    by_caller = Counter()
    last_user = ["?"]

    def charge(pc, cycles):
        fn = owner.get(pc, "?")
        per_fn_cycles[fn] += cycles
        if not fn.startswith("__"):
            last_user[0] = fn
        by_caller[last_user[0]] += cycles
    begin, end = symbols["trace_begin"], symbols["trace_end"]
    pc_re = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
    inside = False
    count = 0
    base = 0
    flash_extra = 0
    prev_pc = None
    prev = None
    prev_ls = False
    buffers = []  # code lines held by the EEFC's two buffers, most recent last
    data_line = None
    mix = Counter()

    def account(pc, next_pc):
        nonlocal base, flash_extra, prev_ls, data_line, count
        size, mnem, ops = insns.get(pc, (2, "?", ""))
        taken = next_pc is not None and next_pc != pc + size
        cycles, prev_ls = base_cycles(mnem, ops, taken, prev_ls)
        base += cycles
        if profile_out:
            per_fn_insns[owner.get(pc, "?")] += 1
            charge(pc, cycles)
        count += 1
        mix[mnem.split(".")[0]] += 1
        # Literal loads from flash go through the one-line data buffer.
        lit = re.search(r"\[pc, #(-?\d+)\]", ops)
        if lit and mnem.startswith("ldr"):
            addr = ((pc + 4) & ~3) + int(lit.group(1))
            if addr < FLASH_END and addr // LINE != data_line:
                flash_extra += WAIT_STATES
                data_line = addr // LINE
                if profile_out:
                    charge(pc, WAIT_STATES)
        return taken

    def fetch(pc):
        # Sequential code streams through the prefetch buffer; a jump to a
        # line the two buffers do not hold stalls for the wait states.
        nonlocal flash_extra
        if pc >= FLASH_END:
            return
        line = pc // LINE
        if line in buffers:
            buffers.remove(line)
            buffers.append(line)
            return
        if buffers and line == buffers[-1] + 1:
            buffers.append(line)  # prefetched
        else:
            flash_extra += WAIT_STATES
            buffers.append(line)
            if profile_out:
                charge(pc, WAIT_STATES)
        del buffers[:-2]

    with open(log, "r", errors="replace") as f:
        for line in f:
            m = pc_re.search(line)
            if not m:
                continue
            pc = int(m.group(1), 16)
            if inside and prev_pc is not None:
                account(prev_pc, pc)
            if pc == begin:
                inside, prev_pc = True, None
                continue
            if pc == end:
                inside, prev_pc = False, None
                continue
            if inside:
                fetch(pc)
                prev_pc = pc
    if count == 0:
        sys.exit("cycle_model: no instruction between the markers")
    cpi0 = base / count
    cpi4 = (base + flash_extra) / count
    print(f"cycle_model instructions={count} cycles_zero_wait={base} cycles_flash_4ws={base + flash_extra} "
          f"cpi_zero_wait={cpi0:.3f} cpi_flash_4ws={cpi4:.3f}")
    top = ", ".join(f"{k} {100 * v / count:.0f}%" for k, v in mix.most_common(8))
    print(f"cycle_model mix: {top}")
    if profile_out:
        total_cycles = base + flash_extra
        with open(profile_out, "w") as f:
            f.write(f"# {count} instructions, {total_cycles} cycles (flash 4 ws) between the markers\n")
            f.write("# insn%  cycle%   instructions     cycles  function (self)\n")
            for fn, n in per_fn_cycles.most_common():
                f.write(f"{100 * per_fn_insns[fn] / count:6.2f} {100 * n / total_cycles:6.2f} "
                        f"{per_fn_insns[fn]:14d} {n:10d}  {fn}\n")
            f.write("\n# cycle%     cycles  function, with the libgcc routines it called\n")
            for fn, n in by_caller.most_common():
                f.write(f"{100 * n / total_cycles:6.2f} {n:10d}  {fn}\n")


if __name__ == "__main__":
    main()
