# base: skeleton
# An import of a module that does not exist (a helper file the student forgot to submit).
from cylinder_helpers import fit_circle  # CORPUS-LINE  # noqa: F401
