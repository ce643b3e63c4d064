"""Reading user YAML files with errors that name the file and the key path.

Only parses and type-checks; the meaning of each file lives in formats/maps.py,
formats/mission.py and formats/schedule.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from formats.errors import InputError

MAX_FILE_BYTES = 16 * 1024 * 1024


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file safely; raise :class:`InputError` for anything unreadable.

    Rejects missing or unreadable files, empty files, binary content (NUL bytes or
    invalid UTF-8), files over 16 MiB, and YAML syntax errors (with line and column).
    Duplicate and unhashable mapping keys are syntax errors too.

    Parameters
    ----------
    path : str or Path, the YAML file.

    Returns
    -------
    Any, the parsed document (a mapping, list or scalar; never None).

    Raises
    ------
    InputError
        For any of the above, naming the file (and the line and column of a syntax error).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(str(path), "", "file not found") from None
    except IsADirectoryError:
        raise InputError(str(path), "", "is a directory, not a file") from None
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read file ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise InputError(str(path), "", f"file too large ({len(raw)} bytes)")
    if b"\x00" in raw:
        raise InputError(str(path), "", "binary file (contains NUL bytes), expected YAML text")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(str(path), "", f"not UTF-8 text (byte {exc.start})") from None
    if not text.strip():
        raise InputError(str(path), "", "file is empty")
    import yaml  # local: keeps `formca --help` light

    try:
        data = yaml.load(text, Loader=_SafeLoaderNoDup)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        what = (exc.problem or exc.context or "syntax error").strip()
        raise InputError(str(path), where, f"YAML syntax error: {what}") from None
    except yaml.YAMLError as exc:  # pragma: no cover - other yaml failures
        raise InputError(str(path), "", f"YAML error: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise InputError(str(path), "", "YAML nesting too deep") from None
    if data is None:
        raise InputError(str(path), "", "file is empty")
    return data


def _make_loader():
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def construct_mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, "unhashable mapping key", key_node.start_mark
                ) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return loader.construct_mapping(node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
    return Loader


#: Largest magnitude of any number in an input file: far beyond any map [m], speed or time,
#: and small enough that squares and norms stay finite (tests/core/test_loader_fuzz.py).
MAX_MAGNITUDE = 1e12

class _LazyLoader:
    _cls = None

    def __call__(self, stream):
        if _LazyLoader._cls is None:
            _LazyLoader._cls = _make_loader()
        return _LazyLoader._cls(stream)


_SafeLoaderNoDup = _LazyLoader()


class Node:
    """A value inside a parsed file, with the file name and key path for errors."""

    __slots__ = ("value", "file", "path")

    def __init__(self, value: Any, file: str, path: str = "") -> None:
        self.value = value
        self.file = file
        self.path = path

    # -- navigation -------------------------------------------------------------------
    def fail(self, message: str) -> InputError:
        """The error for this value (the caller raises it).

        Parameters
        ----------
        message : str, what is wrong.

        Returns
        -------
        InputError naming the file and this node's key path ("<top level>" for the root).
        """
        return InputError(self.file, self.path or "<top level>", message)

    def child(self, key: Any, value: Any) -> Node:
        """The node of one item of this value.

        Parameters
        ----------
        key : mapping key, or int list index (written ``[k]`` in the key path when this value
            is not a mapping). Empty, non-printable or over 40 characters long keys appear
            as the repr of their first 40 characters.
        value : the item's value.

        Returns
        -------
        Node in the same file, its key path extended by ``key``.
        """
        if isinstance(key, int) and not isinstance(self.value, Mapping):
            sub = f"{self.path}[{key}]"
        else:
            text = str(key)
            if not text or not text.isprintable() or len(text) > 40:
                text = repr(text[:40])  # keep the error on one readable line
            sub = f"{self.path}.{text}" if self.path else text
        return Node(value, self.file, sub)

    def mapping(self, required: Iterable[str] = (), optional: Iterable[str] = ()) -> dict[str, Node]:
        """Check this is a mapping with exactly the allowed keys; return child nodes.

        Parameters
        ----------
        required : str keys that must be present (default none).
        optional : str keys that may be present (default none); any other key, and any
            key that is not a string, is an error.

        Returns
        -------
        dict[str, Node], the child node of every key present, in the file's order.

        Raises
        ------
        InputError
            If the value is not a mapping, has an unknown key, or lacks a required key.
        """
        if not isinstance(self.value, Mapping):
            raise self.fail(f"expected a mapping, got {_kind(self.value)}")
        required = list(required)
        allowed = set(required) | set(optional)
        for key in self.value:
            if not isinstance(key, str) or key not in allowed:
                hint = f" (allowed: {', '.join(sorted(allowed))})" if allowed else ""
                raise self.child(key, None).fail(f"unknown key{hint}")
        for key in required:
            if key not in self.value:
                raise self.child(key, None).fail("missing required key")
        return {k: self.child(k, v) for k, v in self.value.items()}

    def kind(self, choices: Iterable[str]) -> str:
        """The ``kind`` key of a mapping that names its variant (its other keys depend on it).

        Parameters
        ----------
        choices : the allowed kinds.

        Returns
        -------
        str, the kind.

        Raises
        ------
        InputError
            If the value is not a mapping, has no ``kind``, or names another kind.
        """
        if not isinstance(self.value, Mapping):
            raise self.fail(f"expected a mapping, got {_kind(self.value)}")
        node = self.child("kind", self.value.get("kind"))
        if "kind" not in self.value:
            raise node.fail("missing required key")
        return node.string(choices)

    def items(self) -> list[tuple[Any, Node]]:
        """The (key, child node) pairs of a mapping whose keys are not fixed names.

        Returns
        -------
        list of (key, Node) in the file's order; keys of any type (e.g. int vehicle ids).

        Raises
        ------
        InputError
            If the value is not a mapping.
        """
        if not isinstance(self.value, Mapping):
            raise self.fail(f"expected a mapping, got {_kind(self.value)}")
        return [(k, self.child(k, v)) for k, v in self.value.items()]

    def seq(self, min_len: int = 0, max_len: int | None = None) -> list[Node]:
        """Check this is a list of an allowed length; return its item nodes.

        Parameters
        ----------
        min_len : int, fewest items allowed (default 0).
        max_len : int, most items allowed (default None: no limit).

        Returns
        -------
        list[Node], one per item, in order.

        Raises
        ------
        InputError
            If the value is not a list or its length is out of range.
        """
        if not isinstance(self.value, (list, tuple)):
            raise self.fail(f"expected a list, got {_kind(self.value)}")
        n = len(self.value)
        if n < min_len:
            raise self.fail(f"expected at least {min_len} items, got {n}")
        if max_len is not None and n > max_len:
            raise self.fail(f"expected at most {max_len} items, got {n}")
        return [self.child(i, v) for i, v in enumerate(self.value)]

    # -- scalars ----------------------------------------------------------------------
    def number(self, *, positive: bool = False, nonneg: bool = False,
               lo: float | None = None, hi: float | None = None) -> float:
        """Check this is a finite number (not a boolean) within +-``MAX_MAGNITUDE``.

        Parameters
        ----------
        positive : bool, require > 0 (default False).
        nonneg : bool, require >= 0 (default False).
        lo, hi : float, inclusive lower and upper limits (default None: none).

        Returns
        -------
        float, the value.

        Raises
        ------
        InputError
            If any check fails.
        """
        v = self.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(f"expected a number, got {_kind(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(f"must be finite, got {v}")
        if abs(v) > MAX_MAGNITUDE:
            raise self.fail(f"must be within +-{MAX_MAGNITUDE:g}, got {v:g}")
        if positive and v <= 0:
            raise self.fail(f"must be > 0, got {_fmt(v)}")
        if nonneg and v < 0:
            raise self.fail(f"must be >= 0, got {_fmt(v)}")
        if lo is not None and v < lo:
            raise self.fail(f"must be >= {_fmt(lo)}, got {_fmt(v)}")
        if hi is not None and v > hi:
            raise self.fail(f"must be <= {_fmt(hi)}, got {_fmt(v)}")
        return v

    def integer(self, *, nonneg: bool = False) -> int:
        """Check this is an integer (not a boolean, not a float such as 1.0).

        Parameters
        ----------
        nonneg : bool, require >= 0 (default False).

        Returns
        -------
        int, the value.

        Raises
        ------
        InputError
            If a check fails.
        """
        v = self.value
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"expected an integer, got {_kind(v)}")
        if nonneg and v < 0:
            raise self.fail(f"must be >= 0, got {v}")
        return int(v)

    def string(self, choices: Iterable[str] | None = None) -> str:
        """Check this is a string that is not empty or blank.

        Parameters
        ----------
        choices : the allowed strings (default None: any).

        Returns
        -------
        str, the value (unstripped).

        Raises
        ------
        InputError
            If a check fails.
        """
        v = self.value
        if not isinstance(v, str) or not v.strip():
            raise self.fail(f"expected a non-empty string, got {_kind(v)}")
        if choices is not None:
            choices = list(choices)
            if v not in choices:
                raise self.fail(f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def boolean(self) -> bool:
        """Check this is true or false (a YAML boolean, not a string or a number).

        Returns
        -------
        bool, the value.

        Raises
        ------
        InputError
            If it is anything else.
        """
        if not isinstance(self.value, bool):
            raise self.fail(f"expected true or false, got {self.value!r}")
        return self.value

    def point(self, dim: int = 2) -> tuple[float, ...]:
        """Check this is a list of ``dim`` numbers (each checked by :meth:`number`).

        Parameters
        ----------
        dim : int, number of coordinates (default 2: [x, y]).

        Returns
        -------
        tuple of ``dim`` floats, the coordinates.

        Raises
        ------
        InputError
            If the value is not a list of ``dim`` numbers.
        """
        items = self.seq()
        if len(items) != dim:
            of = "" if dim == 2 else " of " + str(dim)
            raise self.fail(f"expected a point [x, y]{of}, got {len(items)} values")
        return tuple(item.number() for item in items)


def _kind(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"boolean {v}"
    if isinstance(v, (int, float)):
        return f"number {_fmt(float(v))}"
    if isinstance(v, str):
        s = v if len(v) <= 30 else v[:27] + "..."
        return f"string {s!r}"
    if isinstance(v, Mapping):
        return "a mapping"
    if isinstance(v, (list, tuple)):
        return "a list"
    return type(v).__name__


def _fmt(v: float) -> str:
    return f"{v:g}"
