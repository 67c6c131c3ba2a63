"""The machine description the benchmarks write into their results."""

from gazelink.machine import cpu_fields, describe

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 9R14
flags\t\t: fpu vme sse sse2 fma avx avx2 avx512f avx512_bf16 sha_ni
processor\t: 1
model name\t: AMD EPYC 9R14
flags\t\t: fpu vme sse sse2 fma avx avx2 avx512f avx512_bf16 sha_ni
"""


def test_the_cpu_model_and_its_vector_extensions_are_read_from_cpuinfo():
    assert cpu_fields(CPUINFO) == ("AMD EPYC 9R14", ["avx", "avx2", "avx512_bf16", "avx512f", "fma"])
    assert cpu_fields("") == ("", [])


def test_the_description_names_this_machine():
    d = describe()
    assert set(d) == {"platform", "cpu", "cpus", "vector", "python"}
    assert isinstance(d["cpus"], int) and d["cpus"] >= 1
    assert d["cpu"]
