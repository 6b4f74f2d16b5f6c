"""Export one commit of a git checkout as workspace entries, without touching the checkout."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from grader.intake import IntakeError
from grader.intake.entries import Entry, IntakeLimits
from grader.intake.unpack import safe_name

# The checkout's own .git/config is the student's: nothing it configures may run. Blobs are
# read raw with cat-file (``git archive`` would run the repo's smudge filters and textconv).
_SAFE = ["-c", "core.fsmonitor=false", "-c", "core.hooksPath=/dev/null",
         "-c", "safe.directory=*", "-c", "core.pager=cat"]


def _git_env(repo: Path) -> dict[str, str]:
    """Return an environment without the user's git configuration or prompts.

    The ceiling stops git from walking up into an enclosing repository (the grader's own,
    say) when the submitted folder has no ``.git`` of its own.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env.update(GIT_CONFIG_NOSYSTEM="1", GIT_CONFIG_GLOBAL=os.devnull, GIT_TERMINAL_PROMPT="0",
               GIT_CEILING_DIRECTORIES=str(Path(repo).absolute().parent), LC_ALL="C")
    return env


def _git(repo: Path, *args: str) -> subprocess.CompletedProcess[bytes]:
    """Run git in REPO and return the finished process (never raises on a git failure)."""
    exe = shutil.which("git")
    if exe is None:
        raise IntakeError("git is not installed; cannot grade a commit")
    return subprocess.run([exe, *_SAFE, "-C", str(repo), *args], capture_output=True,
                          env=_git_env(repo), timeout=120, check=False)


def git_entries(
    repo: Path, commit: str, limits: IntakeLimits, skipped: list[tuple[str, str]]
) -> tuple[str, list[Entry], Callable[[], None]]:
    """List the files of COMMIT in REPO as entries that stream the blobs.

    Args:
        repo: A git checkout (a work tree or a bare repository).
        commit: Any revision git understands (hash, prefix, tag, branch).
        limits: Caps (``max_entries``).
        skipped: Appended with links and submodules, which are left out.

    Returns:
        The full commit id, the entries (content read only for kept files), and a function
        to call once the entries are consumed (it stops the ``git cat-file`` process).

    Raises:
        IntakeError: REPO is not a git repository, or COMMIT names no commit in it.
    """
    if commit.startswith("-") or not commit.strip():
        raise IntakeError(f"{commit!r} is not a commit id")
    probe = _git(repo, "rev-parse", "--git-dir")
    if probe.returncode != 0:
        raise IntakeError(f"{repo} is not a git repository, so commit {commit} cannot be read")
    rev = _git(repo, "rev-parse", "--verify", "--quiet", "--end-of-options", f"{commit}^{{commit}}")
    if rev.returncode != 0:
        raise IntakeError(f"there is no commit {commit!r} in the repository {repo}")
    full = rev.stdout.decode().strip()
    tree = _git(repo, "ls-tree", "-r", "-z", "--long", "--full-tree", full)
    if tree.returncode != 0:
        raise IntakeError(f"cannot list commit {full}: {tree.stderr.decode(errors='replace')}")
    records = [r for r in tree.stdout.split(b"\0") if r]
    if len(records) > limits.max_entries:
        raise IntakeError(f"commit {full} has {len(records)} files; the limit is "
                          f"{limits.max_entries}")
    batch = _Batch(repo)
    entries: list[Entry] = []
    for rec in records:
        meta, _, raw_path = rec.partition(b"\t")
        mode, kind, sha, size = meta.split()
        path = raw_path.decode("utf-8", "surrogateescape")
        name = safe_name(path)
        if name is None:
            continue
        if kind == b"commit":
            skipped.append((name + "/", "git submodule (not included in the commit)"))
        elif mode == b"120000":
            skipped.append((name, "symbolic link (not followed)"))
        elif kind == b"blob":
            entries.append(Entry(name, int(size), batch.opener(sha.decode(), int(size))))
    return full, entries, batch.close


class _Batch:
    """One ``git cat-file --batch`` process serving blobs in the order they are opened."""

    def __init__(self, repo: Path) -> None:
        """Remember the repository; the process starts on the first read."""
        self.repo = repo
        self.proc: subprocess.Popen[bytes] | None = None

    def opener(self, sha: str, size: int):
        """Return a function that opens blob SHA as a stream of SIZE bytes."""
        return lambda: _Blob(self, sha, size)

    def request(self, sha: str) -> BinaryIO:
        """Ask for SHA and return the stream positioned at its content."""
        if self.proc is None:
            exe = shutil.which("git") or "git"
            self.proc = subprocess.Popen(
                [exe, *_SAFE, "-C", str(self.repo), "cat-file", "--batch"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                env=_git_env(self.repo),
            )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(sha.encode() + b"\n")
        self.proc.stdin.flush()
        header = self.proc.stdout.readline().split()
        if len(header) != 3 or header[1] != b"blob":
            raise IntakeError(f"git could not read blob {sha}")
        return self.proc.stdout

    def close(self) -> None:
        """Stop the cat-file process."""
        if self.proc is not None:
            if self.proc.stdin:
                self.proc.stdin.close()
            self.proc.wait(timeout=30)
            self.proc = None


class _Blob:
    """A file-like view of exactly SIZE bytes of the batch output (plus its trailing newline)."""

    def __init__(self, batch: _Batch, sha: str, size: int) -> None:
        self.stream = batch.request(sha)
        self.left = size

    def read(self, n: int = -1) -> bytes:
        if self.left <= 0:
            return b""
        n = self.left if n < 0 else min(n, self.left)
        data = self.stream.read(n)
        if not data:
            raise IntakeError("git stopped while sending a file")
        self.left -= len(data)
        return data

    def __enter__(self) -> _Blob:
        return self

    def __exit__(self, *exc: object) -> None:
        # Drain what the copy did not read, then the newline cat-file ends each object with.
        while self.left > 0:
            if not self.read(1024 * 1024):
                break
        self.stream.read(1)
