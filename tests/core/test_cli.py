"""The CLI shell: instant --help (no heavy imports), usage errors exit 2 with one line."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("pybullet", "ompl", "fcl", "control", "slycot", "trimesh", "matplotlib", "scipy", "shapely", "yaml",
         "dask", "distributed", "pyarrow", "pandas", "tqdm", "campaign")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "formca", *args], capture_output=True, text=True, timeout=60)


def test_help_imports_no_heavy_module():
    code = ("import sys; from formca.cli import build_parser; build_parser();"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"heavy modules imported by `formca --help`: {out.stdout.strip()}"


def test_help_lists_commands():
    out = run("--help")
    assert out.returncode == 0
    listed = [line.split()[0] for line in out.stdout.splitlines() if line.startswith("    ")]
    assert listed == ["plan", "check", "execute", "sweep", "report", "warmup"], out.stdout


def test_no_command_and_unknown_command_exit_2():
    assert run().returncode == 2
    out = run("fly")
    assert out.returncode == 2 and "Traceback" not in out.stderr
