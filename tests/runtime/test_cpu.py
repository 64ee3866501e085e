"""dmn_runtime.cpu: the one reader of the CPU, its kind and its native precisions."""
import pytest

from dmn_runtime import cpu
from dmn_runtime.cpu import parse_cpuinfo, with_capabilities

from ..helpers import cpu_of

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC
flags\t\t: fpu sse sse2 avx fma avx2 bmi2 sha_ni
bugs\t\t: sysret_ss_attrs

processor\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse sse2 avx fma avx2 bmi2 sha_ni
"""


def test_cpuinfo_gives_the_first_processors_name_and_flags():
    read = parse_cpuinfo(CPUINFO, cores=2)
    assert (read.model, read.cores, read.kind, read.deciding_flags()) == ("AMD EPYC", 2, "AVX2", "avx2 fma")
    assert {"avx2", "sha_ni"} <= read.flags and "sysret_ss_attrs" not in read.flags


def test_without_cpuinfo_the_flags_are_unknown_not_empty():
    read = parse_cpuinfo(None, cores=4)
    assert (read.flags, read.kind, read.native, read.deciding_flags()) == (None, "unknown CPU", frozenset(), "-")


@pytest.mark.parametrize("flags, kind, bf16, int8", [
    ({"avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8"}, "AMX", True, True),
    ({"avx2", "avx512f", "avx512_vnni", "avx512_bf16"}, "AVX512-BF16", True, True),  # Zen 4, Cooper Lake
    ({"avx2", "avx512f", "avx512_vnni"}, "AVX512-VNNI", False, True),
    ({"avx2", "avx512f"}, "AVX-512", False, False),
    ({"avx2", "avx_vnni"}, "AVX-VNNI", False, True),
    ({"avx2", "fma"}, "AVX2", False, False),
    ({"sse4_2"}, "no AVX2", False, False),
    (set(), "no AVX2", False, False),  # an ARM's /proc/cpuinfo names its flags 'Features'
])
def test_the_kind_and_native_precisions_follow_the_flags(flags, kind, bf16, int8):
    read = cpu_of(flags)
    assert (read.kind, "bf16" in read.native, "int8" in read.native) == (kind, bf16, int8)


@pytest.mark.parametrize("precision, flags, capabilities, expected", [
    ("bf16", {"avx512f", "avx512_bf16"}, (), True),
    ("bf16", {"avx512f", "amx_bf16", "amx_tile"}, (), True),
    ("bf16", {"avx512f", "avx512_vnni"}, ("BF16", "FP32"), False),  # flags known: they decide
    ("bf16", None, ("BF16", "FP32"), True),                        # no /proc/cpuinfo: OpenVINO's word
    ("bf16", None, ("FP32",), False),
    ("int8", {"avx512f", "avx512_vnni"}, (), True),
    ("int8", {"avx2", "avx_vnni"}, (), True),
    ("int8", {"avx512f", "amx_tile", "amx_int8"}, (), True),
    ("int8", {"avx2", "fma"}, ("INT8", "FP32"), False),  # flags known: they decide (OpenVINO says INT8 on AVX2)
    ("int8", None, ("INT8", "FP32"), True),
    ("int8", None, ("FP32",), False),
])
def test_native_instructions_are_read_from_the_cpu_flags_where_known(precision, flags, capabilities, expected):
    assert (precision in with_capabilities(cpu_of(flags), capabilities).native) is expected


def test_what_a_cpu_lacks_is_named_with_the_flags_that_would_do():
    assert cpu_of({"avx2"}).lacks("int8") == (
        "this CPU has no int8 dot-product instructions (avx512_vnni or avx_vnni or amx_int8)")


def test_this_cpu_is_read_once(monkeypatch):
    cpu.this_cpu.cache_clear()
    reads = []
    real_open = open

    def counting_open(path, *args, **kwargs):
        if path == cpu.CPUINFO:
            reads.append(path)
        return real_open(path, *args, **kwargs)
    monkeypatch.setattr("builtins.open", counting_open)
    assert cpu.this_cpu() is cpu.this_cpu()
    assert len(reads) <= 1  # 0 where there is no /proc/cpuinfo
    cpu.this_cpu.cache_clear()
