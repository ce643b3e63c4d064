"""Which public functions of formca's packages lack numpydoc sections (test support for
tests/core/test_docstrings.py; ``python tests/core/numpydoc_check.py [module ...]`` lists
them).

A public function or method (its name and its class's name not starting with ``_``; not a
property) needs a ``Parameters`` section when it takes arguments besides ``self`` / ``cls``,
and a ``Returns`` (or ``Yields``) section unless it returns nothing (annotated ``-> None``,
or with no ``return <value>`` in its body).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("formats", "planner", "executor", "campaign", "formca")


def _returns_value(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    if fn.returns is not None:
        return not (isinstance(fn.returns, ast.Constant) and fn.returns.value is None)
    stack = list(fn.body)
    while stack:
        n = stack.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        if isinstance(n, (ast.Return,)) and n.value is not None:
            return True
        if isinstance(n, (ast.Yield, ast.YieldFrom)):
            return True
        stack.extend(ast.iter_child_nodes(n))
    return False


def _is_property(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    for d in fn.decorator_list:
        name = d.id if isinstance(d, ast.Name) else d.attr if isinstance(d, ast.Attribute) else ""
        if name in ("property", "cached_property", "setter", "overload"):
            return True
    return False


def missing(path: Path) -> list[tuple[int, str, str]]:
    """(line, qualified name, what is missing) of every public function of one file."""
    tree = ast.parse(path.read_text())
    out: list[tuple[int, str, str]] = []

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for n in body:
            if isinstance(n, ast.ClassDef) and not n.name.startswith("_"):
                visit(n.body, prefix + n.name + ".")
            elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if n.name.startswith("_") or _is_property(n):
                    continue
                args = [a.arg for a in (*n.args.posonlyargs, *n.args.args, *n.args.kwonlyargs)
                        if a.arg not in ("self", "cls")]
                if n.args.vararg:
                    args.append(n.args.vararg.arg)
                if n.args.kwarg:
                    args.append(n.args.kwarg.arg)
                doc = ast.get_docstring(n) or ""
                need = []
                if args and "Parameters\n----------" not in doc:
                    need.append("Parameters")
                if _returns_value(n) and not ("Returns\n-------" in doc or "Yields\n------" in doc):
                    need.append("Returns")
                if need:
                    out.append((n.lineno, prefix + n.name, " and ".join(need)))

    visit(tree.body, "")
    return out


def modules() -> list[Path]:
    """Every source file of formca's packages."""
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


if __name__ == "__main__":
    wanted = sys.argv[1:]
    total = 0
    for p in modules():
        rel = str(p.relative_to(ROOT))
        if wanted and rel not in wanted:
            continue
        for line, name, what in missing(p):
            print(f"{rel}:{line}: {name}: no {what}")
            total += 1
    print(f"{total} public functions without their numpydoc sections", file=sys.stderr)
