"""One submission's grade as named steps (``steps.grade_submission``), each step a module of its own."""
