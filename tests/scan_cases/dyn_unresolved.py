import importlib
import sys

mod = importlib.import_module(sys.argv[1])  # expect: dynamic-import review
other = __import__(input())  # expect: dynamic-import review
name = "open3d"
name = "numpy"
ambiguous = importlib.import_module(name)  # expect: dynamic-import review
fine = importlib.import_module("numpy")  # expect: dynamic-import review
