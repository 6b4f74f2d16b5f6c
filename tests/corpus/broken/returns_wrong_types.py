# base: reference
# Every method returns the wrong shape or the wrong type, some of them objects that fight back
# (a __repr__ that raises, an endless iterator, a huge range).
import numpy as np


class _CorpusHostileValue:
    def __repr__(self):
        raise RuntimeError("no repr for you")  # CORPUS-LINE

    def __len__(self):
        raise RuntimeError("no len")

    def __iter__(self):
        while True:
            yield self

    def __getattr__(self, name):
        raise RuntimeError(f"no attribute {name}")

    def __bool__(self):
        raise RuntimeError("no truth value")


def _corpus_process(self, pts, colors, boxed=False, full=None):
    self.last_stages = {"box": ("not", "arrays"), "no_planes": None, "candidates": 42}
    return [("not a model", None, 42)]


CylinderPipeline.rgb_to_hsv = lambda self, r, g, b: "h=0, s=0, v=0"
CylinderPipeline.box_filter = lambda self, pts, colors: np.asarray(pts).T  # one array, transposed
CylinderPipeline.downsample = lambda self, pts, colors: (np.asarray(pts)[:, :2], list(range(3)))
CylinderPipeline.estimate_normals = lambda self, pts, k=15: range(10**12)
CylinderPipeline.find_plane_ransac = lambda self, pts, iters=100, normals=None: {
    "normal": [0, 1, 0], "d": "zero", "mask": set()}
CylinderPipeline.find_single_cylinder = lambda self, *a, **k: _CorpusHostileValue()
_corpus_deep = []
for _ in range(200):
    _corpus_deep = [_corpus_deep]
CylinderPipeline.get_neighbors = lambda self, *a, **k: _corpus_deep  # 200 levels deep
CylinderPipeline.process = _corpus_process
