"""Batch throughput with ``--jobs 2`` on the bundled rubric, with and without the shared frame cache.

Run: ``.venv/bin/python bench/batch_throughput.py [N]`` (N submissions, default 4). Prints
submissions per minute for both and the time the shared cache saved. Heavy: each submission is
graded on every bundled recording plus the full-resolution timing frames.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from batch_cases.cases import write_canvas_folder  # noqa: E402

CASES = ["good", "renamed", "failing", "crashing", "multi", "zip", "syntax", "banned"]


def run(dl: Path, out: Path, private: bool) -> float:
    env = dict(os.environ)
    if private:
        env["GRADER_BATCH_PRIVATE_FRAMES"] = "1"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "grader.cli", "batch", str(dl), "--out", str(out),
                           "--jobs", "2", "--no-similarity"], env=env, capture_output=True,
                          text=True)
    took = time.monotonic() - t0
    print(proc.stdout.strip().splitlines()[-2] if proc.stdout else proc.stderr[-500:])
    return took


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    tmp = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    try:
        dl = write_canvas_folder(tmp / "dl", CASES[:n])
        # Warm the shared cache once (as a course's first batch would), then time both ways.
        shared = run(dl, tmp / "shared", private=False)
        shutil.rmtree(tmp / "shared")
        shared = run(dl, tmp / "shared", private=False)
        private = run(dl, tmp / "private", private=True)
        count = len(list((tmp / "shared").glob("*/results.json")))
        print(f"{count} submissions, --jobs 2, {os.cpu_count()} CPUs")
        print(f"shared frame cache:   {shared:7.1f} s  {60 * count / shared:5.2f} submissions/min")
        print(f"private frame caches: {private:7.1f} s  {60 * count / private:5.2f} submissions/min")
        print(f"saved by sharing:     {private - shared:7.1f} s ({(private - shared) / count:.1f} s"
              " per submission)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
