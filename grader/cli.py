"""The ``grader`` command line: one sub-command per job, each in its own module."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable

from grader import __version__

EXIT_OK, EXIT_USAGE, EXIT_FAULT = 0, 2, 3

# command path -> (module, function, help). The module is imported only when the command runs,
# so a slow or broken import in one command never affects another.
COMMANDS: dict[tuple[str, ...], tuple[str, str, str]] = {
    ("run",): ("grader.run", "cli_run", "grade one submission"),
    ("check",): ("grader.selfcheck", "cli_check", "self-check your work (public checks only)"),
    ("batch",): ("grader.batch.runner", "cli_batch", "grade a folder or a Canvas download"),
    ("batch", "merge"): ("grader.batch.runner", "cli_merge", "merge the shards of a batch"),
    ("checkoff",): ("grader.checkoff.sheet", "cli_checkoff", "write the oral-checkoff sheet"),
    ("checkoff", "record"): ("grader.checkoff.record", "cli_record", "store the TA's checkoff"),
    ("fixtures", "make"): ("grader.recordings.generate", "cli_make", "generate recordings"),
    ("truth", "make"): ("grader.recordings.truthmake", "cli_truth_make", "truth from the reference"),
    ("truth", "review"): ("grader.truthreview", "cli_truth_review", "picture the truth, flag doubts"),
    ("build", "student"): ("grader.build", "cli_build_student", "build the student edition"),
    ("gradescope", "build"): ("grader.gradescope", "cli_gradescope_build", "build autograder.zip"),
    ("cache",): ("grader.cache", "cli_cache", "show the cache's size, prune or clear it"),
}


def _args_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("submission", help=".zip, folder, .py file, or git checkout")
    p.add_argument("--out", default="grader-out", help="output folder (default grader-out/)")
    p.add_argument("--rubric", default=None, help="rubric YAML (default assignment1)")
    p.add_argument("--bags", default=None, help="folder of recordings with truth sidecars")
    p.add_argument("--commit", default=None, help="grade this commit of a git checkout")
    p.add_argument("--quick", action="store_true",
                   help="grade on the bundled 320x180 recordings (default: 1280x720)")
    p.add_argument("--engine", choices=("standin", "rclpy"), default=None,
                   help="ROS engine: the stand-in (default) or real rclpy (needs the ros extra)")
    # Used by ``grader batch`` for each child run; not part of the documented interface.
    p.add_argument("--frame-cache", default=None, help=argparse.SUPPRESS)
    p.add_argument("--label", default=None, help=argparse.SUPPRESS)
    p.add_argument("--forbid", action="append", default=[], help=argparse.SUPPRESS)
    p.add_argument("--public-only", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--no-reference", action="store_true", help=argparse.SUPPRESS)
    # A batch's job: its share of the machine's memory (MB) and CPUs.
    p.add_argument("--share-memory-mb", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--share-cpus", type=float, default=None, help=argparse.SUPPRESS)


def _args_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", nargs="?", default=".", help="your submission (default: here)")
    p.add_argument("--out", default="grader-check", help="output folder")
    p.add_argument("--quick", action="store_true",
                   help="grade on the bundled 320x180 recordings (default: 1280x720)")


def _args_batch(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="folder of submissions or a Canvas bulk-download zip "
                                 "(grader batch merge DIR ... --out DIR: merge shards)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--jobs", default="auto",
                   help="submissions graded at once: auto (default: as many as the CPUs "
                        "and memory fit) or a number")
    p.add_argument("--force", action="store_true",
                   help="run --jobs N even when that many do not fit")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="grade only the K-th of N parts (merge them with batch merge)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per submission")
    p.add_argument("--rubric", default=None)
    p.add_argument("--bags", default=None)
    p.add_argument("--quick", action="store_true",
                   help="grade on the bundled 320x180 recordings (default: 1280x720)")
    p.add_argument("--roster", default=None, help="roster CSV mapping ids to names/SIS ids")
    p.add_argument("--assignment-id", default="0", help="Canvas assignment id for grades.csv")
    p.add_argument("--assignment-name", default="Assignment 1")
    p.add_argument("--no-similarity", action="store_true")


def _args_batch_merge(p: argparse.ArgumentParser) -> None:
    p.add_argument("parts", nargs="+", metavar="DIR", help="the output folder of each shard")
    p.add_argument("--out", required=True, help="the merged output folder")
    p.add_argument("--rubric", default=None)
    p.add_argument("--assignment-id", default="0", help="Canvas assignment id for grades.csv")
    p.add_argument("--assignment-name", default="Assignment 1")
    p.add_argument("--no-similarity", action="store_true")


def _args_checkoff(p: argparse.ArgumentParser) -> None:
    p.add_argument("submission")
    p.add_argument("--results", default="grader-out", help="folder of results.json")


def _args_checkoff_record(p: argparse.ArgumentParser) -> None:
    p.add_argument("submission")
    p.add_argument("--results", default="grader-out")
    p.add_argument("--deduct", type=float, default=None)
    p.add_argument("--note", default="")
    p.add_argument("--file", default=None, help="a filled checkoff YAML")


def _args_fixtures_make(p: argparse.ArgumentParser) -> None:
    p.add_argument("--full", action="store_true", help="full resolution, into the cache")
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--only", nargs="*", default=None, help="names of recordings to make")


def _args_truth_make(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording")
    p.add_argument("--topic", default="/oakd/points")
    p.add_argument("--force", action="store_true", help="overwrite an existing sidecar")


def _args_truth_review(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording")
    p.add_argument("--topic", default="/oakd/points")
    p.add_argument("--out", default=None, help="the page (default RECORDING.truth-review.html)")


def _args_build_student(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True)


def _args_cache(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", nargs="?", default="show", choices=("show", "prune", "clear"),
                   help="show (default): size per part; prune: stale and least recently "
                        "used caches beyond the cap; clear: everything")
    p.add_argument("--max", default=None,
                   help="prune: the cap, e.g. 800M, 3G or 2x (the recordings served; "
                        "default 2x)")
    p.add_argument("--dry-run", action="store_true", help="prune: only say what would go")
    p.add_argument("--keep-recordings", action="store_true",
                   help="clear: keep the rendered recordings")


def _args_gradescope_build(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="autograder.zip")
    p.add_argument("--rubric", default=None)


# Each command's arguments (kept here so ``grader --help`` needs no imports).
_ARGUMENTS: dict[tuple[str, ...], Callable[[argparse.ArgumentParser], None]] = {
    ("run",): _args_run,
    ("check",): _args_check,
    ("batch",): _args_batch,
    ("batch", "merge"): _args_batch_merge,
    ("checkoff",): _args_checkoff,
    ("checkoff", "record"): _args_checkoff_record,
    ("fixtures", "make"): _args_fixtures_make,
    ("truth", "make"): _args_truth_make,
    ("truth", "review"): _args_truth_review,
    ("build", "student"): _args_build_student,
    ("cache",): _args_cache,
    ("gradescope", "build"): _args_gradescope_build,
}


def _add_arguments(path: tuple[str, ...], p: argparse.ArgumentParser) -> None:
    """Declare the arguments of the command at ``path`` (none for a group)."""
    add = _ARGUMENTS.get(path)
    if add is not None:
        add(p)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser for every command."""
    parser = argparse.ArgumentParser(prog="grader", description=__doc__)
    parser.add_argument("--version", action="version", version=f"grader {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for path, (_mod, _fn, help_text) in COMMANDS.items():
        if len(path) == 1:
            p = sub.add_parser(path[0], help=help_text)
            p.set_defaults(_path=path)
            _add_arguments(path, p)
            if path[0] in ("checkoff",):
                # ``checkoff record`` hangs off the same word; parsed by hand in main().
                pass
        else:
            head = path[0]
            if head not in groups:
                if head in ("checkoff", "batch"):
                    continue
                g = sub.add_parser(head, help=f"{head} commands")
                groups[head] = g.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
                g.set_defaults(_path=None, _group=g)
            p = groups[head].add_parser(path[1], help=help_text)
            p.set_defaults(_path=path)
            _add_arguments(path, p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    Returns:
        The exit status: 0 when a result was written, 2 for bad arguments, 3 for a grader fault.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if tuple(argv[:2]) in (("checkoff", "record"), ("batch", "merge")):
        # A sub-command of a command that takes a positional argument itself: parsed apart.
        path = (argv[0], argv[1])
        p = argparse.ArgumentParser(prog=f"grader {path[0]} {path[1]}")
        _add_arguments(path, p)
        try:
            args = p.parse_args(argv[2:])
        except SystemExit as exc:
            return int(exc.code or 0) and EXIT_USAGE
        args._path = path
    else:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0) and EXIT_USAGE
        if not getattr(args, "_path", None):
            group = getattr(args, "_group", parser)
            group.print_help(sys.stderr)
            return EXIT_USAGE
    module, fn, _ = COMMANDS[args._path]
    return int(getattr(importlib.import_module(module), fn)(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
