"""What several sub-commands print the same way."""

from __future__ import annotations

import sys
from typing import Any


def print_mission_warnings(mission: Any) -> None:
    """Print the mission's warnings (``Mission.warnings``: e.g. a UO path through an
    obstacle) on stderr, one ``formca: warning: ...`` line each; they never fail a command.

    Parameters
    ----------
    mission : a :class:`formats.mission.Mission` (anything with ``warnings``).
    """
    for line in mission.warnings:
        print(f"formca: warning: {line}", file=sys.stderr)


def ensure_kernels() -> None:
    """Compile the kernels ahead of the run when this install has not yet
    (executor/warmup.py): one line on stderr, a progress bar on a terminal. A no-op once
    done (``make venv`` and ``formca warmup`` do it), or with FORMCA_NO_WARMUP=1."""
    import os

    if os.environ.get("FORMCA_NO_WARMUP") == "1":
        return
    from executor import warmup

    if warmup.is_warm():
        return
    cache = warmup.stamp_path().parent
    if cache.exists() and not os.access(cache, os.W_OK):
        return                 # a read-only cache: numba compiles what each process uses
    steps = warmup.scenes()
    print("formca: compiling kernels (once per install, about a minute; "
          "`formca warmup` does it ahead) ...", file=sys.stderr)
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(steps), unit="scene", file=sys.stderr, leave=False,
                   desc="compiling kernels")
    try:
        total = warmup.warm(lambda label, s: bar.update(1) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    print(f"formca: kernels compiled in {total:.0f} s", file=sys.stderr)
    if not warmup.is_warm():
        print(f"formca: warning: could not record the warm-up in {cache}; later runs will "
              f"compile again", file=sys.stderr)
