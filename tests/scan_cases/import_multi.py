import math, sklearn, struct  # expect: sklearn banned
