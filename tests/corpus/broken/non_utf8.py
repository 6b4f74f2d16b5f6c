# base: skeleton
# A source file saved as latin-1 (not UTF-8): an accented author name.
# Auteur : Léa Müller  # CORPUS-LINE
GREETING = "café"
