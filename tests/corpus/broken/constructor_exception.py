# base: reference
# An exception in the node's constructor (after the pipeline was built): the frames cannot run,
# the pipeline's methods can still be graded.
_corpus_init = CylinderProcessorNode.__init__


def _corpus_broken_init(self):
    _corpus_init(self)
    self.declare_parameter("voxel_size", 0.02)
    self.cfg.voxel_size = self.get_parameter("voxel").value  # CORPUS-LINE


CylinderProcessorNode.__init__ = _corpus_broken_init
