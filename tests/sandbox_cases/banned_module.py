# fmt: off
# ruff: noqa
"""Imports banned modules: json (importable, banned by the test) and sklearn (not installed)."""

try:
    import json

    HAVE_JSON = True
except ModuleNotFoundError as exc:
    HAVE_JSON = str(exc)

try:
    from sklearn.cluster import DBSCAN  # noqa: F401

    HAVE_SKLEARN = True
except ModuleNotFoundError as exc:
    HAVE_SKLEARN = str(exc)

from scipy.spatial import cKDTree  # noqa: F401, E402  - allowed


def status():
    try:
        from scipy.spatial import distance  # noqa: F401

        dist = True
    except ModuleNotFoundError as exc:
        dist = str(exc)
    return {"json": HAVE_JSON, "sklearn": HAVE_SKLEARN, "distance": dist}
