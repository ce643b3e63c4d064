"""Every public function of formca's packages documents its arguments and its result in
numpydoc sections (tests/core/numpydoc_check.py states the rule), except the modules of the
Level 2 control step listed below, whose kernel and stage interfaces are documented in their
module and kernel docstrings."""

from __future__ import annotations

from tests.core.numpydoc_check import ROOT, missing, modules

#: Modules of the Level 2 control step (stage, policy step, kernels and the packed buffers
#: they share), documented per module rather than per function.
STEP_MODULES = frozenset({
    "executor/level2/kernels.py", "executor/level2/stage.py", "executor/level2/predictive.py",
    "executor/level2/reactions.py", "executor/level2/paper.py", "executor/level2/evasion.py",
    "executor/level2/evasion_kernels.py", "executor/level2/obstacle_kernels.py",
    "executor/level2/obstacles.py", "executor/pipeline.py", "executor/packing.py",
    "executor/sim/kernels.py", "executor/control/kernels.py",
})


def test_public_functions_have_numpydoc_sections() -> None:
    gaps = [f"{p.relative_to(ROOT)}:{line}: {name}: no {what}"
            for p in modules() if str(p.relative_to(ROOT)) not in STEP_MODULES
            for line, name, what in missing(p)]
    assert not gaps, "\n".join(gaps)


def test_the_step_modules_exist() -> None:
    # the exemption names real files (a renamed module leaves the list, not the rule)
    assert {str(p.relative_to(ROOT)) for p in modules()} >= STEP_MODULES
