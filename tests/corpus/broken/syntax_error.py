# base: skeleton
# A syntax error: a helper left half-written.
def classify_color(h, s, v:  # CORPUS-LINE
    return "red"
