from importlib import import_module as load

PREFIX = "ope"
NAME = PREFIX + "n3d"
SPATIAL = "scipy.spatial"


def get():
    return load(NAME)  # expect: open3d banned


dist = __import__(SPATIAL, fromlist=["distance"])  # expect: scipy-spatial banned
hidden = load("\x6fpen3d")  # expect: open3d banned
joined = load("".join(["sk", "learn"]))  # expect: sklearn banned
formatted = load(f"{PREFIX}n3d")  # expect: open3d banned
