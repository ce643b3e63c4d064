"""Every public function of formca's packages documents its arguments and its result in
numpydoc sections (tests/core/numpydoc_check.py states the rule)."""

from __future__ import annotations

from tests.core.numpydoc_check import ROOT, missing, modules


def test_public_functions_have_numpydoc_sections() -> None:
    gaps = [f"{p.relative_to(ROOT)}:{line}: {name}: no {what}"
            for p in modules() for line, name, what in missing(p)]
    assert not gaps, "\n".join(gaps)


def test_the_checker_sees_the_packages() -> None:
    # the rule covers the Level 2 step's modules too (a moved package leaves the rule empty)
    names = {str(p.relative_to(ROOT)) for p in modules()}
    assert {"executor/level2/step.py", "executor/level2/stage.py",
            "executor/level2/kernels.py", "executor/pipeline.py"} <= names
