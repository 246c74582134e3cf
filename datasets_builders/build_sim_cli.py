"""`forge-build-sim`'s entry point: `forge_datasets.build_sim.main` with NumPy's AVX-512 kernels off and
OpenBLAS on its AVX2 (Haswell) kernels.

NumPy picks its SIMD kernels once, when it is first imported, from what the CPU offers, and so does the
OpenBLAS it ships (its matrix products); their AVX-512 kernels round some results differently in the last
bit from the AVX2 ones, and MPPI's rollouts through MuJoCo's contacts grow that bit into other
demonstrations. Measured (docs/dataset.md, "Same command, another CPU"): the benchmark's 64-px command
gave content hash 9ad03b98 on an AMD EPYC of family 26 (AVX-512; its OpenBLAS picked AVX2 kernels there)
and, with NumPy's AVX-512 kernels off, 8a27d4ff, the bytes of the two AVX2 EPYCs it was built on before;
on one of family 25, model 17 (AVX-512, OpenBLAS picked its SkylakeX kernels) NumPy's switch alone gave
d995447d, and 3 hammer demonstrations came out 60, 20, 146 frames long, as on the AVX2 machines, only with
OpenBLAS held to its AVX2 kernels as well (58, 21, 146 without). So this module, which imports nothing that
imports NumPy, sets both libraries' own switches before build_sim does. A value you set yourself (even "")
is kept; `built_with.numpy_avx512` and `built_with.openblas_core` in the build's meta/forge_build.json say
which kernels it ran with.
"""

from __future__ import annotations

import os
from pathlib import Path

NUMPY_SIMD_SWITCH = "NPY_DISABLE_CPU_FEATURES"
# NumPy's x86 AVX-512 dispatch targets: a name the CPU lacks is ignored, as on an AVX2 CPU or another
# architecture (NumPy raises only an ImportWarning, hidden by default, for a name it does not dispatch)
NUMPY_AVX512 = "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"
OPENBLAS_SWITCH = "OPENBLAS_CORETYPE"
OPENBLAS_AVX2 = "Haswell"  # its AVX2 kernels; forced to "Zen" it runs these too (the core name it then reports)


def avx2_x86(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool:
    """Whether OpenBLAS's Haswell kernels can run here (an x86 CPU with AVX2 and FMA, as Linux lists its flags);
    elsewhere OpenBLAS is left to choose."""
    try:
        flags = next((line.split(":", 1)[1].split() for line in cpuinfo.read_text().splitlines()
                      if line.startswith("flags")), [])
    except OSError:
        return False
    return "avx2" in flags and "fma" in flags


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault(NUMPY_SIMD_SWITCH, NUMPY_AVX512)
    if avx2_x86():
        os.environ.setdefault(OPENBLAS_SWITCH, OPENBLAS_AVX2)
    from .build_sim import main as build

    build(argv)


if __name__ == "__main__":
    main()
