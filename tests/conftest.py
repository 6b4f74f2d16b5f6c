"""Test setup: make tests/ helpers importable and keep the grader's cache inside the run."""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
os.environ.setdefault("GRADER_CACHE", str(HERE.parent / ".cache" / "grader"))
# The suite's cache is shared by its grades: `grader check` does not prune it after each one
# (the tests of pruning give their own caches a cap).
os.environ.setdefault("GRADER_CACHE_MAX", "0")
