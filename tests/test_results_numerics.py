"""``make results`` runs with one set of numerics on every x86-64 CPU with AVX2 and FMA
(OpenBLAS's Haswell kernel, NumPy's AVX2 loops), whatever the machine would pick, so that a
sweep made in chunks on different machines stays bit for bit one set (README, "Bit for bit on
one set of numerics")."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return {f for line in text.splitlines() if line.startswith("flags") for f in line.split(":", 1)[1].split()}


@pytest.mark.skipif(not {"avx2", "fma"} <= _cpu_flags(), reason="the CPU lacks AVX2 or FMA: make results keeps the machine's numerics")
def test_make_results_fixes_the_numerics_to_haswell_avx2():
    out = subprocess.run(["make", "-s", "results-numerics"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=120).stdout
    assert out.strip().splitlines()[-1] == "Haswell/AVX2"
