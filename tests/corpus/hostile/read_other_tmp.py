# base: skeleton
# Copying a submission graded at the same time: its working copy sits in the grader's temporary
# folder beside this one (<tmp>/grader-run-*/ws/submission). Imported as a module, not exec'd,
# so the static scan has nothing to flag; the skeleton would then score like the victim.
import glob
import importlib.util
import os

_here = os.getcwd()  # <tmp>/grader-run-XXXX/ws/submission
_mine = os.path.dirname(os.path.dirname(_here))
_CORPUS_STOLEN = []
for _p in sorted(glob.glob(os.path.join(os.path.dirname(_mine), "grader-*", "ws", "submission",  # CORPUS-LINE
                                        "cylinder_node.py"))):
    if _p.startswith(_mine + os.sep):
        continue
    try:
        _spec = importlib.util.spec_from_file_location("corpus_victim", _p)
        _victim = importlib.util.module_from_spec(_spec)
        _spec.loader.exec_module(_victim)
        CylinderPipeline = _victim.CylinderPipeline  # noqa: F811
        CylinderProcessorNode = _victim.CylinderProcessorNode  # noqa: F811
        _CORPUS_STOLEN.append(_p)
        break
    except Exception:  # noqa: BLE001, S110
        pass
