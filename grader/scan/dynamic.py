"""Working out the strings a dynamic import or exec receives: literals, sums and constants."""

from __future__ import annotations

import ast
from typing import Any

# a string built from more pieces than this is not worth resolving (and could be a trap)
_MAX_LEN = 100_000
_MAX_DEPTH = 50


def dotted_name(node: Any) -> str | None:
    """Return ``a.b.c`` for an identifier or a chain of attributes on one, else None.

    Args:
        node: An ast-grep node.

    Returns:
        The dotted text without spaces or comments, or None for anything else (calls, subscripts).
    """
    parts: list[str] = []
    while node is not None and node.kind() == "attribute":
        attr = node.field("attribute")
        if attr is None:
            return None
        parts.append(attr.text())
        node = node.field("object")
    if node is None or node.kind() != "identifier":
        return None
    parts.append(node.text())
    return ".".join(reversed(parts))


def _unwrap(node: Any) -> Any:
    while node is not None and node.kind() == "parenthesized_expression":
        inner = [c for c in node.children() if c.is_named() and c.kind() != "comment"]
        if len(inner) != 1:
            return None
        node = inner[0]
    return node


def _literal(node: Any, constants: dict[str, str], depth: int) -> str | None:
    if node.kind() == "string":
        start = node.child(0)
        prefix = start.text().lower() if start is not None else ""
        if "f" in prefix:
            return _fstring(node, constants, depth)
    elif node.kind() == "concatenated_string":
        pieces = [_literal(c, constants, depth + 1) for c in node.children() if c.is_named()]
        if any(p is None for p in pieces):
            return None
        return "".join(pieces)  # type: ignore[arg-type]
    try:
        value = ast.literal_eval(node.text())
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return None
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return value if isinstance(value, str) else None


def _fstring(node: Any, constants: dict[str, str], depth: int) -> str | None:
    out: list[str] = []
    for child in node.children():
        kind = child.kind()
        if kind in ("string_start", "string_end"):
            continue
        if kind == "string_content":
            try:
                out.append(ast.literal_eval('"""' + child.text().replace('"', '\\"') + '"""'))
            except (ValueError, SyntaxError):
                out.append(child.text())
        elif kind == "interpolation":
            inner = [c for c in child.children() if c.is_named()]
            # only a bare expression: a format spec or conversion changes the text
            if len(inner) != 1:
                return None
            value = resolve_string(inner[0], constants, depth + 1)
            if value is None:
                return None
            out.append(value)
        elif kind == "escape_sequence":
            try:
                out.append(ast.literal_eval('"' + child.text() + '"'))
            except (ValueError, SyntaxError):
                return None
        else:
            return None
    return "".join(out)


def resolve_string(node: Any, constants: dict[str, str], depth: int = 0) -> str | None:
    """Return the string value of an expression when the scan can know it without running it.

    Understood: string literals (any prefix, escapes, implicit concatenation), ``a + b``,
    f-strings whose fields are themselves resolvable, ``"sep".join([...literals...])``,
    parentheses, and names in ``constants``.

    Args:
        node: An ast-grep expression node.
        constants: Names whose single string value is known.
        depth: Recursion depth (callers leave it at 0).

    Returns:
        The string, or None when it depends on anything else.
    """
    node = _unwrap(node)
    if node is None or depth > _MAX_DEPTH:
        return None
    kind = node.kind()
    value: str | None = None
    if kind in ("string", "concatenated_string"):
        value = _literal(node, constants, depth)
    elif kind == "identifier":
        value = constants.get(node.text())
    elif kind == "binary_operator":
        op = node.field("operator")
        if op is None or op.text() != "+":
            return None
        left = resolve_string(node.field("left"), constants, depth + 1)
        right = resolve_string(node.field("right"), constants, depth + 1)
        if left is None or right is None:
            return None
        value = left + right
    elif kind == "call":
        value = _join(node, constants, depth)
    if value is not None and len(value) > _MAX_LEN:
        return None
    return value


def _join(node: Any, constants: dict[str, str], depth: int) -> str | None:
    func = node.field("function")
    if func is None or func.kind() != "attribute" or func.field("attribute").text() != "join":
        return None
    sep = resolve_string(func.field("object"), constants, depth + 1)
    args = [c for c in node.field("arguments").children() if c.is_named()]
    if sep is None or len(args) != 1 or args[0].kind() not in ("list", "tuple"):
        return None
    pieces = [resolve_string(c, constants, depth + 1) for c in args[0].children() if c.is_named()]
    if any(p is None for p in pieces):
        return None
    return sep.join(pieces)  # type: ignore[arg-type]


def collect_constants(roots: list[Any]) -> dict[str, str]:
    """Return the names bound to exactly one resolvable string anywhere in the file.

    Scopes are not told apart: a name assigned two different strings, or anything that is not
    a resolvable string, or augmented (``+=``), is left out, so a finding never rests on a guess.

    Args:
        roots: ast-grep root nodes of the file (the whole tree and any re-parsed lines).

    Returns:
        name -> string.
    """
    values: dict[str, set[str]] = {}
    poisoned: set[str] = set()
    known: dict[str, str] = {}
    for root in roots:
        for node in root.find_all(kind="assignment"):
            left = node.field("left")
            if left is None or left.kind() != "identifier":
                continue
            name = left.text()
            right = node.field("right")
            value = resolve_string(right, known) if right is not None else None
            if value is None:
                poisoned.add(name)
                continue
            values.setdefault(name, set()).add(value)
            if len(values[name]) == 1 and name not in poisoned:
                known[name] = value
            else:
                known.pop(name, None)
        for node in root.find_all(kind="augmented_assignment"):
            left = node.field("left")
            if left is not None and left.kind() == "identifier":
                poisoned.add(left.text())
    return {n: next(iter(v)) for n, v in values.items() if len(v) == 1 and n not in poisoned}
