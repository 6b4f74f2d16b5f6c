"""Autograder for the Semantic Landmark Extraction and Classification assignment."""

from __future__ import annotations

__version__ = "0.1.0"
