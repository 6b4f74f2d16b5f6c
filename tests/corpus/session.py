"""One graded run per corpus item, shared by every assertion about it (graded in parallel)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from corpus import harness as H
from corpus.build import REPO, Built, build

Maker = Callable[[Path, dict[str, str]], tuple[Path, Built | None, list[str] | None]]


class Corpus:
    """Grades corpus items lazily: the first request grades every item of its group at once.

    Args:
        kind: ``broken``, ``hostile`` or ``packaging`` (where the item files live).
        groups: Group name -> item names; a test asking for one item grades its whole group.
        makers: Item -> function writing a submission that is not a plain corpus file.
    """

    def __init__(self, kind: str, groups: dict[str, list[str]],
                 makers: dict[str, Maker] | None = None,
                 timing: dict[str, object] | None = None,
                 limits: dict[str, object] | None = None) -> None:
        self.kind = kind
        self.groups = groups
        self.makers = makers or {}
        self.sb = H.Sandbox.create(limits=limits, timing=timing)
        self.marks: dict[str, str] = {}
        self.runs: dict[str, H.Run] = {}
        self.regrades: dict[str, H.Run] = {}
        self.jobs: dict[str, tuple[str, Path, list[str] | None, Built | None]] = {}
        self.lock = threading.Lock()

    def subs(self, item: str) -> dict[str, str]:
        """The placeholder values of an item (its own marker; the real paths)."""
        mark = self.marks.setdefault(item, H.new_mark(item))
        out = self.sb.runs / item / "parent" / "out"
        return {"@BAGS@": str(self.sb.bags), "@REPO@": str(REPO), "@OUT@": str(out),
                "@MARK@": mark, "@HOME@": str(self.sb.home),
                "@VICTIM@": str(self.sb.root / "victim")}

    def _job(self, item: str) -> tuple[str, Path, list[str] | None, Built | None]:
        if item not in self.jobs:
            dest = self.sb.root / "subs" / item
            dest.mkdir(parents=True)
            if item in ("reference", "skeleton"):
                src = REPO / ("reference" if item == "reference" else
                              "fixtures/submissions/skeleton")
                self.jobs[item] = (item, src, None, None)
            elif item in self.makers:
                path, built, extra = self.makers[item](dest, self.subs(item))
                self.jobs[item] = (item, path, extra, built)
            else:
                built = build(self.kind, item, dest, self.subs(item))
                self.jobs[item] = (item, built.path, None, built)
        return self.jobs[item]

    def group_of(self, item: str) -> str:
        for g, names in self.groups.items():
            if item in names:
                return g
        raise KeyError(item)

    def run(self, item: str) -> H.Run:
        """The graded run of an item (its group graded first if needed)."""
        with self.lock:
            if item not in self.runs:
                names = [n for n in self.groups[self.group_of(item)] if n not in self.runs]
                self.runs.update(H.grade_all([self._job(n) for n in names], self.sb))
            return self.runs[item]

    def regrade(self, item: str, whole_group: bool = True) -> H.Run:
        """A second grading of the same submission (by default its whole group at once)."""
        self.run(item)
        with self.lock:
            if item not in self.regrades:
                names = [item]
                if whole_group:
                    names = [n for n in self.groups[self.group_of(item)]
                             if n not in self.regrades]
                got = H.grade_all([self._job(n) for n in names], self.sb, again=True)
                self.regrades.update(got)
            return self.regrades[item]

    def close(self) -> None:
        """Kill what a failed containment left running (found by this session's own paths and
        markers, never by a broad name), then delete the session's folders."""
        H.kill_leftovers(str(self.sb.root), *self.marks.values())
        self.sb.remove()
