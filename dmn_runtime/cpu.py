"""The CPU this process runs on: the one reader of its name and feature flags (``/proc/cpuinfo``, read once), its
kind (the instruction set that decides what runs fastest), and which reduced precisions it runs natively.

Every part reads the CPU here: the backend and precision choice (``backends.choice``), the OpenVINO session, the
benchmarks' machine record, training's bf16 autocast and the tests' markers.
"""
from __future__ import annotations

import functools
import os
import platform
from dataclasses import dataclass, replace

CPUINFO = "/proc/cpuinfo"


@dataclass(frozen=True)
class Instructions:
    """What a reduced precision needs of the CPU: any of these /proc/cpuinfo flags, or, where there is no
    /proc/cpuinfo, this entry of OpenVINO's OPTIMIZATION_CAPABILITIES."""
    flags: tuple[str, ...]
    capability: str
    what: str  # for messages


NEEDS = {"bf16": Instructions(("avx512_bf16", "amx_bf16"), "BF16", "bf16 instructions"),  # AVX512-BF16, AMX tiles
         "int8": Instructions(("avx512_vnni", "avx_vnni", "amx_int8"), "INT8",  # VNNI on AVX512 or AVX2, AMX
                              "int8 dot-product instructions")}

# CPU kinds, the first whose flag the CPU has: what the backends' fastest kernels use (oneDNN's ISA levels).
KINDS = (("AMX", "amx_bf16"), ("AVX512-BF16", "avx512_bf16"), ("AVX512-VNNI", "avx512_vnni"), ("AVX-512", "avx512f"),
         ("AVX-VNNI", "avx_vnni"), ("AVX2", "avx2"))
NO_AVX2 = "no AVX2"     # a CPU with flags, none of KINDS' (an old x86, an ARM: its flags are 'Features')
UNKNOWN = "unknown CPU"  # no /proc/cpuinfo (macOS, Windows)
# The flags that decide a CPU's kind and its reduced precisions (named beside every figure measured on it).
DECIDING_FLAGS = ("avx2", "fma", "avx512f", "avx_vnni", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16",
                  "amx_int8")


@dataclass(frozen=True)
class Cpu:
    """A CPU as /proc/cpuinfo describes it (``parse_cpuinfo``): ``flags`` None where there is no such file; its
    ``kind`` (the first of KINDS whose flag it has, NO_AVX2, or UNKNOWN without flags) and ``native``, the reduced
    precisions ("bf16", "int8") it has the instructions for: by its flags where known, else by OpenVINO's
    OPTIMIZATION_CAPABILITIES (``with_capabilities``), else none."""
    model: str
    flags: frozenset[str] | None
    cores: int
    kind: str
    native: frozenset[str]

    def lacks(self, precision: str) -> str:
        """Which instructions ``precision`` needs and this CPU lacks (a message's part)."""
        needs = NEEDS[precision]
        return f"this CPU has no {needs.what} ({' or '.join(needs.flags)})"

    def deciding_flags(self) -> str:
        """Its flags among DECIDING_FLAGS, as the docs name a CPU kind ('avx2 fma'); '-' where it has none."""
        return " ".join(flag for flag in DECIDING_FLAGS if self.flags and flag in self.flags) or "-"


def parse_cpuinfo(text: str | None, cores: int) -> Cpu:
    """The text of /proc/cpuinfo (None: there is none) -> Cpu; its first processor's 'model name' and 'flags'."""
    if text is None:
        return Cpu(platform.processor() or platform.machine(), None, cores, UNKNOWN, frozenset())
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = frozenset(fields.get("flags", "").split())
    return Cpu(fields.get("model name") or platform.processor() or platform.machine(), flags, cores,
               next((kind for kind, flag in KINDS if flag in flags), NO_AVX2),
               frozenset(precision for precision, needs in NEEDS.items() if flags & set(needs.flags)))


def with_capabilities(cpu: Cpu, capabilities: tuple[str, ...]) -> Cpu:
    """A CPU without flags (no /proc/cpuinfo) -> the same, its ``native`` precisions those of OpenVINO's
    OPTIMIZATION_CAPABILITIES ('FP32', 'BF16', 'INT8', ...); a CPU with flags: itself (they decide)."""
    if cpu.flags is not None:
        return cpu
    return replace(cpu, native=frozenset(precision for precision, needs in NEEDS.items()
                                         if needs.capability in capabilities))


@functools.cache
def this_cpu() -> Cpu:
    """This machine's CPU, read once; its cores: those this process may run on (its affinity where the platform
    has it)."""
    try:
        with open(CPUINFO) as handle:
            text = handle.read()
    except OSError:
        text = None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return parse_cpuinfo(text, cores)
