"""formca — formation-based collision avoidance for groups of autonomous vehicles.

Thin command-line package; the work is done by the ``planner`` and ``executor`` packages.

Importing it pins numpy's SIMD kernels to x86-64-v3 (AVX2 and FMA) for this process and the
processes it starts, unless ``NPY_DISABLE_CPU_FEATURES`` is set already: numpy picks its
AVX-512 kernels on CPUs that have them, and their results differ from the AVX2 kernels' in
the last bit, which a long closed-loop run can turn into a different outcome
(docs/formats.md, "Determinism"). It takes effect only when it comes before numpy's import.
"""

import os as _os

__version__ = "0.1.0"

#: numpy's dispatch targets switched off: AVX-512 and above (numpy >= 2.4's names).
NUMPY_SIMD_OFF = "X86_V4 AVX512_ICL AVX512_SPR"
_os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", NUMPY_SIMD_OFF)
