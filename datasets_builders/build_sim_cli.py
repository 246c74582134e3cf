"""`forge-build-sim`'s entry point: `forge_datasets.build_sim.main` with NumPy's AVX-512 kernels off.

NumPy picks its SIMD kernels once, when it is first imported, from what the CPU offers, and its AVX-512
kernels round some results differently in the last bit from its AVX2 ones; MPPI's rollouts through
MuJoCo's contacts grow that bit into other demonstrations. Measured (docs/dataset.md, "Same command,
another CPU"): the benchmark's 64-px command gave content hash 9ad03b98 on an AVX-512 AMD EPYC and, on
the same machine with NumPy's AVX-512 kernels off, 8a27d4ff, the bytes of the two AVX2 EPYCs it was built
on before. So this module, which imports nothing that imports NumPy, sets NumPy's own switch before
build_sim does. A value you set yourself (even "") is kept; `built_with.numpy_avx512` in the build's
meta/forge_build.json says which kernels it ran with.
"""

from __future__ import annotations

import os

NUMPY_SIMD_SWITCH = "NPY_DISABLE_CPU_FEATURES"
# NumPy's x86 AVX-512 dispatch targets: a name the CPU lacks is ignored, as on an AVX2 CPU or another
# architecture (NumPy raises only an ImportWarning, hidden by default, for a name it does not dispatch)
NUMPY_AVX512 = "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault(NUMPY_SIMD_SWITCH, NUMPY_AVX512)
    from .build_sim import main as build

    build(argv)


if __name__ == "__main__":
    main()
