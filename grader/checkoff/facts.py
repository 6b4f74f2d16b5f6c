"""Code facts read off a submission with ast-grep: pipeline functions, RANSAC settings, loops."""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

from ast_grep_py import SgNode, SgRoot

from grader.checkoff.hueband import HUE_NAMES, read_bands

# Pipeline roles in the order a TA walks the code; a function takes the first role whose
# words its name contains (students rename methods: publish_viz -> publish, helpers added).
ROLES: list[tuple[str, tuple[str, ...]]] = [
    ("callback", ("callback",)),
    ("viz", ("marker", "publish", "viz", "pc2", "to_msg")),
    ("box", ("box", "passthrough", "pass_through", "crop")),
    ("voxel", ("downsample", "voxel")),
    ("normals", ("normal",)),
    ("plane", ("plane",)),
    ("cluster", ("cluster",)),
    ("cylinder", ("cylinder",)),
    ("hsv", ("hsv",)),
    ("classify", ("classify", "color", "colour", "label")),
]
ROLE_TITLES = {
    "callback": "ROS callback", "box": "box filter", "voxel": "voxel grid",
    "normals": "normal estimation", "plane": "plane RANSAC", "cluster": "clustering",
    "cylinder": "cylinder RANSAC", "hsv": "RGB to HSV", "classify": "colour labelling",
    "viz": "publishing",
}
# The rubric check whose result says how a role's function fared.
ROLE_CHECKS = {
    "box": "box_filter", "voxel": "voxel_grid", "plane": "plane_removal",
    "cylinder": "cylinder_f1", "hsv": "rgb_to_hsv", "classify": "color_labels",
    "callback": "stage_clouds",
}
_POINT_NAMES = {"pts", "points", "cloud", "xyz", "colors", "colours", "pc", "data", "raw_data",
                "point_list", "cloud_points", "normals", "rgb", "candidates", "remaining"}
_HUE_NAMES = set(HUE_NAMES)
_NUM = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?(?![\w.])")


@dataclass
class Ref:
    """A place in the student's code: file, 1-based line range and the text there."""

    file: str
    line: int
    end: int
    text: str  # the first line's text, stripped (what a question quotes)

    def span(self) -> str:
        return f"{self.file}:{self.line}" + (f"-{self.end}" if self.end > self.line else "")


@dataclass
class Function:
    """A function or method of the submission."""

    name: str
    qualname: str
    file: str
    line: int
    end: int
    role: str | None
    stub: bool
    called: bool  # referenced anywhere else in the submission's code
    params: list[str] = field(default_factory=list)

    @property
    def length(self) -> int:
        return self.end - self.line + 1


@dataclass
class Setting:
    """A numeric (or vector) setting: ``self.name = value`` or ``name=value`` default."""

    name: str
    value: Any
    ref: Ref


@dataclass
class Facts:
    """Everything extracted; JSON-able via :meth:`to_dict`."""

    files: list[str] = field(default_factory=list)
    functions: list[Function] = field(default_factory=list)
    settings: dict[str, Setting] = field(default_factory=dict)
    loops: list[dict[str, Any]] = field(default_factory=list)  # {ref, function, over}
    ransac: dict[str, dict[str, Any]] = field(default_factory=dict)  # plane / cylinder
    axis_lines: list[Ref] = field(default_factory=list)
    center_lines: list[Ref] = field(default_factory=list)
    hue_tests: list[dict[str, Any]] = field(default_factory=list)  # {ref, numbers, bands}
    voxel: dict[str, Any] = field(default_factory=dict)  # {how, refs}
    box: dict[str, Any] = field(default_factory=dict)  # {min, max, refs}
    cv2_hsv: Ref | None = None
    kdtree: list[Ref] = field(default_factory=list)
    parse_errors: list[str] = field(default_factory=list)

    def role(self, role: str) -> Function | None:
        """The first non-trivial function with that role."""
        cands = [f for f in self.functions if f.role == role]
        main = ("find", "ransac", "fit", "detect", "segment", "filter", "downsample", "voxel",
                "estimate", "classify", "callback", "rgb_to_hsv")
        cands.sort(key=lambda f: (f.stub, not any(w in f.name.lower() for w in main), -f.length))
        return cands[0] if cands else None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _ref(file: str, node: SgNode, lines: list[str]) -> Ref:
    r = node.range()
    line = r.start.line + 1
    text = lines[line - 1].strip() if 0 < line <= len(lines) else node.text().split("\n")[0]
    return Ref(file, line, r.end.line + 1, text)


def _line_ref(file: str, line: int, lines: list[str]) -> Ref:
    return Ref(file, line, line, lines[line - 1].strip())


def _literal(text: str) -> Any:
    """A number, or a list of numbers from ``[..]`` / ``np.array([..])``; else None."""
    t = text.strip()
    m = re.fullmatch(r"(?:np|numpy)\.array\(\s*(\[.*\])\s*(?:,.*)?\)", t, re.S)
    if m:
        t = m.group(1)
    if re.fullmatch(r"[\[(].*[\])]", t, re.S):
        nums = _NUM.findall(t)
        inner = re.sub(r"[\s\[\]()]", "", t)
        if nums and all(re.fullmatch(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", p) for p in inner.split(",") if p):
            return [float(n) for n in nums]
        return None
    try:
        return int(t) if re.fullmatch(r"-?\d+", t) else float(t)
    except ValueError:
        return None


def _is_stub(fn: SgNode) -> bool:
    body = fn.field("body")
    if body is None:
        return False
    stmts = [c for c in body.children() if c.is_named() and c.kind() != "comment"]
    real = []
    for s in stmts:
        t = s.text().strip()
        if s.kind() == "expression_statement" and (t.startswith(('"', "'", 'r"', "r'")) or t == "..."):
            continue  # docstring or ellipsis
        real.append(t)
    if not real:
        return True
    return all(t in ("pass", "return", "return None") or t.startswith("raise NotImplementedError")
               for t in real)


def _role(name: str) -> str | None:
    low = name.lower()
    if low.startswith("__"):
        return None
    for role, words in ROLES:
        if any(w in low for w in words):
            if role == "classify" and ("hsv" in low or "pc2" in low):
                continue
            return role
    return None


def _qualname(fn: SgNode, name: str) -> str:
    for anc in fn.ancestors():
        if anc.kind() == "class_definition":
            cname = anc.field("name")
            return f"{cname.text()}.{name}" if cname else name
    return name


def _enclosing(node: SgNode, funcs: list[tuple[SgNode, Function]]) -> Function | None:
    best = None
    line = node.range().start.line + 1
    for _n, f in funcs:
        if f.line <= line <= f.end and (best is None or f.line >= best.line):
            best = f
    return best


def extract_facts(sources: dict[str, str], graded_file: str | None = None) -> Facts:
    """Read the submission's code facts.

    Args:
        sources: Student source text by relative path (the graded file and its local imports).
        graded_file: The graded file, listed first.

    Returns:
        The facts. A file ast-grep cannot parse is noted in ``parse_errors`` and skipped.
    """
    facts = Facts()
    order = sorted(sources, key=lambda p: (p != graded_file, p))
    parsed: list[tuple[str, SgNode, list[str]]] = []
    for rel in order:
        if not rel.endswith(".py"):
            continue
        text = sources[rel]
        try:
            root = SgRoot(text, "python").root()
        except Exception as exc:  # ast-grep raises plain exceptions on bad input
            facts.parse_errors.append(f"{rel}: {exc}")
            continue
        facts.files.append(rel)
        parsed.append((rel, root, text.splitlines()))
    # Each name's uses: ``\bname\b`` matches exactly the word runs equal to it, so one count
    # of all word runs serves every function.
    words = Counter(re.findall(r"\w+", "\n".join(sources[r] for r, _, _ in parsed)))
    funcs: list[tuple[SgNode, Function]] = []
    for rel, root, lines in parsed:
        for fn in root.find_all(kind="function_definition"):
            name_node = fn.field("name")
            if name_node is None:
                continue
            name = name_node.text()
            r = fn.range()
            params = []
            pnode = fn.field("parameters")
            if pnode is not None:
                params = [c.text() for c in pnode.children() if c.is_named()]
            uses = words[name]
            f = Function(name, _qualname(fn, name), rel, r.start.line + 1, r.end.line + 1,
                         _role(name), _is_stub(fn), uses > 1, params)
            funcs.append((fn, f))
            facts.functions.append(f)
            for p in params:
                m = re.fullmatch(r"(\w+)\s*(?::[^=]+)?=\s*(.+)", p)
                if m and _literal(m.group(2)) is not None:
                    facts.settings.setdefault(
                        f"{name}.{m.group(1)}",
                        Setting(m.group(1), _literal(m.group(2)), _ref(rel, fn, lines)),
                    )
        _settings(facts, rel, root, lines)
        _loops(facts, rel, root, lines, funcs)
        _hue(facts, rel, root, lines, funcs)
        for node in root.find_all(pattern="$M.cvtColor($$$A)"):
            if "HSV" in node.text():
                facts.cv2_hsv = facts.cv2_hsv or _ref(rel, node, lines)
        for i, ln in enumerate(lines, 1):
            if "cKDTree" in ln or "KDTree(" in ln:
                facts.kdtree.append(_line_ref(rel, i, lines))
    _ransac(facts, parsed, funcs)
    _axis(facts, parsed, funcs)
    _voxel(facts, parsed, funcs)
    _box(facts, parsed, funcs)
    return facts


def _settings(facts: Facts, rel: str, root: SgNode, lines: list[str]) -> None:
    for node in root.find_all(kind="assignment"):
        left, right = node.field("left"), node.field("right")
        if left is None or right is None:
            continue
        lt = left.text()
        m = re.fullmatch(r"(?:self\.(?:cfg\.|config\.)?)?([A-Za-z_]\w*)", lt)
        if not m:
            continue
        val = _literal(right.text())
        if val is None:
            continue
        name = m.group(1)
        # Module constants and config attributes; a plain local in a method is not a setting.
        is_attr = lt.startswith("self.")
        is_const = name.isupper() and not any(a.kind() == "function_definition"
                                              for a in node.ancestors())
        if is_attr or is_const:
            facts.settings.setdefault(name, Setting(name, val, _ref(rel, node, lines)))


def point_loop_over(node: SgNode) -> str | None:
    """What a ``for`` loop or comprehension iterates, when that is a cloud's points.

    Args:
        node: A ``for_statement`` or ``for_in_clause``.

    Returns:
        The iterated expression (``pts``, ``self.points``, ``read_points(msg)``), or None
        when the loop goes over something else (iterations, clusters, colours).
    """
    right = node.field("right")
    if right is None:
        return None
    it = right.text().replace(" ", "")
    over = None
    m = re.match(r"range\(len\((\w+(?:\.\w+)*)\)\)", it) or re.match(
        r"range\((\w+(?:\.\w+)*)\.shape\[0\]\)", it)
    if m:
        over = m.group(1).split(".")[-1]
    elif re.match(r"(?:enumerate|zip)\(", it):
        inner = re.findall(r"[(,](\w+)", it)
        over = next((x for x in inner if x in _POINT_NAMES), None)
    elif re.fullmatch(r"[\w.]+", it) and it.split(".")[-1] in _POINT_NAMES:
        over = it  # pts, self.points, msg.points, ...
    elif "read_points" in it or "iter_unpack" in it:
        over = it
    if over is None:
        return None
    last = over.split(".")[-1]
    if not (last in _POINT_NAMES or "read_points" in it or "unpack" in it
            or any(w in last for w in ("pts", "point", "cloud"))):
        return None
    return over


def _loops(facts: Facts, rel: str, root: SgNode, lines: list[str], funcs) -> None:
    nodes = list(root.find_all(kind="for_statement")) + list(root.find_all(kind="for_in_clause"))
    for node in nodes:
        over = point_loop_over(node)
        if over is None:
            continue
        enc = _enclosing(node, funcs)
        facts.loops.append({"ref": _ref(rel, node, lines), "function": enc.qualname if enc else None,
                            "over": over, "kind": "comprehension" if node.kind() == "for_in_clause"
                            else "for loop"})


# Parents through which a hue comparison is still part of one condition: `h < 20 or h >= 335`,
# `(h > 300) & (h < 345)`, `not (...)`, `np.logical_or(..., ...)`.
_CONDITION = {"boolean_operator", "parenthesized_expression", "not_operator", "unary_operator"}


def _condition(node: SgNode) -> SgNode:
    """The whole condition a hue comparison is part of."""
    while True:
        p = node.parent()
        if p is None:
            return node
        kind = p.kind()
        if kind == "binary_operator":
            op = p.field("operator")
            if op is None or op.text() not in ("&", "|"):
                return node
        elif kind == "argument_list":
            call = p.parent()
            fn = call.field("function") if call is not None and call.kind() == "call" else None
            if fn is None or fn.text().rsplit(".", 1)[-1] not in ("logical_and", "logical_or"):
                return node
            p = call
        elif kind not in _CONDITION:
            return node
        node = p


def _hue(facts: Facts, rel: str, root: SgNode, lines: list[str], funcs) -> None:
    seen: dict[tuple[int, int], dict[str, Any]] = {}
    for node in root.find_all(kind="comparison_operator"):
        t = node.text()
        names = set(re.findall(r"[A-Za-z_]\w*", t))
        hue_ref = bool(names & _HUE_NAMES) or bool(re.search(r"hsv\w*\[(?:\.\.\.,\s*|:,\s*)?0\]", t))
        if not hue_ref:
            continue
        enc = _enclosing(node, funcs)
        if enc is not None and enc.role not in ("hsv", "classify", None, "cylinder", "callback"):
            continue
        if enc is not None and enc.role == "hsv":
            continue  # inside rgb_to_hsv the comparisons pick the max channel, not a colour
        nums = [float(n) for n in _NUM.findall(t)]
        nums = [n for n in nums if 1.0 < n <= 360.0]
        if not nums:
            continue
        cond = _condition(node)
        r = cond.range()
        key = (r.start.index, r.end.index)
        if key in seen:
            seen[key]["numbers"] += nums  # `h < 10 or h > 160` is one test
            continue
        # The hues this condition accepts; None when its literals do not settle it.
        seen[key] = {"ref": _ref(rel, cond, lines), "numbers": nums,
                     "function": enc.qualname if enc else None,
                     "bands": read_bands(cond.text())}
        facts.hue_tests.append(seen[key])


def _body_lines(f: Function, parsed) -> list[tuple[int, str]]:
    for rel, _root, lines in parsed:
        if rel == f.file:
            return [(i, lines[i - 1]) for i in range(f.line, min(f.end, len(lines)) + 1)]
    return []


def _cfg_refs(f: Function, parsed) -> list[str]:
    names = []
    for _i, ln in _body_lines(f, parsed):
        names += re.findall(r"(?:self\.)?(?:cfg|config|params)\.(\w+)", ln)
    return list(dict.fromkeys(names))


def _ransac(facts: Facts, parsed, funcs) -> None:
    for role, sample in (("plane", 3), ("cylinder", 2)):
        f = facts.role(role)
        if f is None or f.stub:
            continue
        info: dict[str, Any] = {"function": f.qualname, "sample_size": sample,
                                "ref": Ref(f.file, f.line, f.end, _body_lines(f, parsed)[0][1].strip())}
        used = _cfg_refs(f, parsed)
        iters = None
        for n in used:
            s = facts.settings.get(n)
            if s is not None and "iter" in n.lower() and isinstance(s.value, int):
                iters = {"value": s.value, "name": n, "ref": s.ref}
                break
        if iters is None:
            for key, s in facts.settings.items():
                if key.startswith(f"{f.name}.") and "iter" in s.name.lower() and isinstance(s.value, int):
                    iters = {"value": s.value, "name": s.name, "ref": s.ref}
                    break
        if iters is None:
            for i, ln in _body_lines(f, parsed):
                m = re.search(r"range\(\s*(\d+)\s*\)", ln) or re.search(r"size=\(\s*(\d+)\s*,", ln)
                if m and int(m.group(1)) >= 10:
                    iters = {"value": int(m.group(1)), "name": "literal", "ref": Ref(f.file, i, i, ln.strip())}
                    break
        if iters is not None:
            info["iterations"] = iters
        thresholds = []
        for n in used:
            s = facts.settings.get(n)
            if s is not None and isinstance(s.value, (int, float)) and re.search(
                    r"dist|thresh|tol|eps|band|margin", n.lower()):
                thresholds.append({"name": n, "value": s.value, "ref": s.ref})
        if not thresholds:
            for i, ln in _body_lines(f, parsed):
                m = re.search(r"(?:<=?|>=?)\s*(0\.\d+)\b", ln)
                if m:
                    thresholds.append({"name": "literal", "value": float(m.group(1)),
                                       "ref": Ref(f.file, i, i, ln.strip())})
                    break
        info["thresholds"] = thresholds
        facts.ransac[role] = info


def _axis(facts: Facts, parsed, funcs) -> None:
    f = facts.role("cylinder")
    if f is None or f.stub:
        return
    body = _body_lines(f, parsed)
    cross = [Ref(f.file, i, i, ln.strip()) for i, ln in body if "cross(" in ln]
    assign = [Ref(f.file, i, i, ln.strip()) for i, ln in body
              if re.match(r"\s*axis\w*\s*(?:\[[^\]]*\])?\s*[*/+-]?=", ln)]
    facts.axis_lines = (cross + [a for a in assign if a.line not in {c.line for c in cross}])[:6]
    facts.center_lines = [Ref(f.file, i, i, ln.strip()) for i, ln in body
                          if re.match(r"\s*(?:center|centre|c1|c2|cen)\w*\s*=", ln)][:4]


def _voxel(facts: Facts, parsed, funcs) -> None:
    f = facts.role("voxel")
    if f is None:
        return
    if f.stub:
        facts.voxel = {"how": "stub", "function": f.qualname,
                       "refs": [Ref(f.file, f.line, f.end, _body_lines(f, parsed)[0][1].strip())]}
        return
    body = _body_lines(f, parsed)
    avg = [Ref(f.file, i, i, ln.strip()) for i, ln in body
           if re.search(r"bincount|add\.at|\.mean\(|np\.mean|reduceat|/\s*counts", ln)]
    uniq = [Ref(f.file, i, i, ln.strip()) for i, ln in body if "unique(" in ln]
    first = any("return_index" in r.text for r in uniq)
    colour_avg = [r for r in avg if re.search(r"col|rgb", r.text)]
    if colour_avg:
        how = "averages the colours of the points in each voxel"
    elif avg:
        how = "averages the points in each voxel (colours: see the lines)"
    elif first:
        how = "keeps the first point of each voxel (np.unique return_index): no averaging"
    elif uniq:
        how = "np.unique on voxel keys; how colour is reduced is not obvious"
    else:
        how = "no np.unique or averaging found"
    facts.voxel = {"how": how, "function": f.qualname, "refs": (colour_avg or avg or uniq)[:4],
                   "unique": uniq[:2]}


def _box(facts: Facts, parsed, funcs) -> None:
    lo = next((facts.settings[n] for n in ("box_min", "min_bound", "box_lo", "bbox_min", "min_xyz")
               if n in facts.settings), None)
    hi = next((facts.settings[n] for n in ("box_max", "max_bound", "box_hi", "bbox_max", "max_xyz")
               if n in facts.settings), None)
    f = facts.role("box")
    out: dict[str, Any] = {"function": f.qualname if f else None, "stub": bool(f and f.stub)}
    if lo is not None and isinstance(lo.value, list) and len(lo.value) == 3:
        out["min"], out["min_ref"] = lo.value, lo.ref
    if hi is not None and isinstance(hi.value, list) and len(hi.value) == 3:
        out["max"], out["max_ref"] = hi.value, hi.ref
    if "min" not in out and f is not None and not f.stub:
        lits = [Ref(f.file, i, i, ln.strip()) for i, ln in _body_lines(f, parsed)
                if re.search(r"[<>]=?\s*-?\d+(?:\.\d+)?", ln)]
        if lits:
            out["literal_refs"] = lits[:6]
    facts.box = out
