"""formca pins numpy's SIMD kernels to x86-64-v3 (formca/__init__.py; docs/formats.md,
"Determinism"): in the test process, in a process that imports formca before numpy, and a
value the user set stays."""

from __future__ import annotations

import os
import subprocess
import sys

import formca

PROBE = ("import formca, os; from numpy._core import _multiarray_umath as m; "
         "print(os.environ['NPY_DISABLE_CPU_FEATURES'], '|', "
         "m.__cpu_features__.get('X86_V4', False), m.__cpu_features__.get('AVX512_ICL', False))")


def test_this_process_runs_numpy_without_its_avx512_kernels():
    from numpy._core import _multiarray_umath as m

    assert os.environ["NPY_DISABLE_CPU_FEATURES"] == formca.NUMPY_SIMD_OFF
    assert not m.__cpu_features__.get("X86_V4", False)
    assert not m.__cpu_features__.get("AVX512_ICL", False)


def test_a_process_that_imports_formca_first_pins_numpy_and_a_users_value_stays():
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == [*formca.NUMPY_SIMD_OFF.split(), "|", "False", "False"]
    env["NPY_DISABLE_CPU_FEATURES"] = "AVX512_SPR"
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out[:2] == ["AVX512_SPR", "|"]
