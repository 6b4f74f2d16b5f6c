"""Hue bands read off real code, and the hue question true of the code it cites."""

from __future__ import annotations

import math

import pytest

from grader.checkoff.facts import extract_facts
from grader.checkoff.hueband import contains, describe, read_bands
from grader.checkoff.questions import build_questions, load_bank
from grader.resources import rubrics_dir

BANK = load_bank(rubrics_dir() / "assignment1" / "questions.yaml")
INF = math.inf


@pytest.mark.parametrize("text, inside, outside", [
    ("if hue < 20.0 or hue >= 335.0:", [0, 19.9, 335, 339, 359], [20, 100, 334.9]),  # wrapped
    ("h >= 335", [335, 350], [334, 0]),  # one-sided
    ("20 > h", [0, 19], [20, 30]),  # one-sided, hue on the right
    ("elif 35 <= h < 85:", [35, 84.9], [34.9, 85]),  # chained
    ("0 <= h < 20 or 335 <= h <= 360", [0, 10, 340, 360], [20, 200]),  # two chained, wrapped
    ("(h > 300) & (h < 345)", [301, 344], [300, 345]),  # NumPy mask
    ("(hsv[:, 0] < 15) | (hsv[:, 0] > 165)", [0, 170], [15, 100, 165]),
    ("np.logical_or(h < 10, h > 160)", [5, 170], [10, 100]),
    ("h > 90 and h < 150 and s > 0.3", [100], [90, 150]),  # saturation is not a hue bound
    ("not (20 <= h < 335)", [10, 335, 340], [20, 200]),
    ("float(mean_h) < 30", [29], [30]),
])
def test_bands_read_as_the_code_reads_them(text, inside, outside):
    bands = read_bands(text)
    assert bands is not None, text
    for h in inside:
        assert contains(bands, h), (text, h, bands)
    for h in outside:
        assert not contains(bands, h), (text, h, bands)


@pytest.mark.parametrize("text", [
    "hue < self.red_hi or hue >= self.red_lo",  # bounds the code does not settle
    "h < 20 or s < 0.1",  # something besides the hue accepts
    "abs(h - 340) < 20",  # arithmetic on the hue
    "h == 0",
    "h < RED_MAX",
])
def test_unsettled_conditions_are_not_read(text):
    assert read_bands(text) is None


def test_bands_in_words():
    assert describe(read_bands("hue < 20.0 or hue >= 335.0")) == "below 20 or from 335 up"
    assert describe(read_bands("35 <= h <= 85")) == "from 35 to 85"
    assert describe(read_bands("h > 35 and h < 85")) == "above 35 to below 85"
    assert read_bands("h < 30 or h < 50") == [(-INF, 50.0, False, False)]  # merged


def node(classify: str) -> dict[str, str]:
    body = "\n".join("    " + ln for ln in classify.strip().splitlines())
    return {"node.py": f"import numpy as np\n\n\ndef classify_color(rgb):\n    hue = rgb[0]\n{body}\n"}


def hue_question(src: dict[str, str], h: float = 339.0) -> str:
    run = {"cylinder_colors": [{"color": "red", "h": h, "s": 0.2, "v": 0.7}]}
    qs = build_questions(extract_facts(src, "node.py"), run, BANK, src)
    (q,) = [q for q in qs if q.id == "hue_thresholds"]
    return q.text


def test_a_wrapped_band_that_accepts_the_hue_is_said_to():
    """The real submission's line: red 339° is accepted by `hue >= 335.0`."""
    text = hue_question(node('''
if hue < 20.0 or hue >= 335.0:
    return "red"
if 90.0 <= hue < 150.0:
    return "green"
return None
'''))
    assert "None of" not in text
    assert "line 6 (`if hue < 20.0 or hue >= 335.0:`) accepts it: hue below 20 or from 335 up" in text


def test_a_one_sided_chain_names_the_test_that_takes_it():
    text = hue_question(node('''
if hue >= 300:
    return "red"
if hue < 60:
    return "yellow"
return None
'''), h=339.0)
    assert "line 6 (`if hue >= 300:`) accepts it: hue from 300 up" in text


def test_a_band_that_misses_the_hue_says_so_truly():
    text = hue_question(node('''
if 0 <= hue < 20:
    return "red"
if 90 <= hue < 150:
    return "green"
return None
'''))
    assert ("None of your hue tests (line 6, `if 0 <= hue < 20:` and 1 more) accepts it, so "
            "whatever comes after them labels it.") in text


def test_an_else_that_takes_the_rest_is_not_called_unlabelled():
    text = hue_question(node(
        'if 90 <= hue < 150:\n    return "green"\nelif 200 <= hue < 260:\n    return "blue"\n'
        'else:\n    return "red"'))
    assert "None of your hue tests" in text and "whatever comes after them labels it" in text


def test_without_a_premise_the_question_is_asked_plainly():
    """A bound in a variable: where 339° lands is not in the code."""
    text = hue_question(node('if hue >= RED_LO or hue < 20:\n    return "red"\nreturn None'))
    assert "None of" not in text and "accepts it" not in text
    assert text.startswith("The red cylinder's points have a mean hue of 339°")


def test_the_reports_hue_strip_draws_the_bands_the_code_accepts():
    from grader.pages import hue_tests
    from grader.report.svg import hue_strip

    src = node('if hue < 20.0 or hue >= 335.0:\n    return "red"\nif RED_LO <= hue < 330:\n    return "pink"')
    tests = hue_tests({"extra_data": {"graded_file": "node.py"}}, src)
    assert [t["bands"] for t in tests] == [[[0.0, 20.0], [335.0, 360.0]], None]
    svg = hue_strip([], [], [{"line": 6, "lo": lo, "hi": hi} for lo, hi in tests[0]["bands"]])
    assert svg.count('class="band"') == 2 and "line 6 accepts 335–360°" in svg


# -- the measured hue printed as finely as the comparison it is quoted against needs --------------

RED_BAND = 'if 331 <= hue < 336:\n    return "red"\nreturn None'


def _measured(text: str) -> float:
    import re

    return float(re.search(r"mean hue of ([0-9.]+)°", text).group(1))


@pytest.mark.parametrize("h, shown", [
    (335.7, "335.7"),  # within rounding of `< 336`: rounded to 336 it would read rejected
    (335.96, "335.96"),
    (335.9999, "335.9999"),
    (330.6, "330.6"),  # within rounding of `331 <=` from below: 331 would read accepted
    (331.0, "331"),  # on the bound: 331 is true of it
    (333.4, "333"),  # clear of both bounds: whole degrees
    (336.2, "336.2"),  # just past `< 336`: 336 would read accepted
])
def test_a_hue_within_rounding_of_a_threshold_is_shown_on_its_side(h, shown):
    text = hue_question(node(RED_BAND), h=h)
    assert f"mean hue of {shown}°" in text, text
    accepted = 331 <= h < 336
    # The premise read off the printed number is the code's verdict on the measured one.
    assert (331 <= _measured(text) < 336) == accepted
    if accepted:
        assert "(`if 331 <= hue < 336:`) accepts it" in text
    else:
        assert "None of your hue tests" in text


def test_precision_keeps_every_bound_on_its_side():
    from grader.checkoff.questions import precise

    assert precise(335.7, [336.0]) == "335.7"
    assert precise(335.7, []) == "336"
    assert precise(12.3449, [12.34], digits=1) == "12.345"
    assert precise(-0.04, [0.0]) == "-0.04"
    for h in (330.5 + k * 0.0137 for k in range(800)):
        for bounds in ([331.0, 336.0], [335.0], [20.0, 335.0]):
            text = precise(h, bounds)
            assert all((float(text) > b) == (h > b) and (float(text) < b) == (h < b)
                       for b in bounds), (h, bounds, text)
