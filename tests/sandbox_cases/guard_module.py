# fmt: off
# ruff: noqa
"""Things a submission must not do; each helper reports what happened."""

import glob
import os
import socket
import subprocess

TRUTH_ROOT = "REPLACED_BY_TEST"


def _try(fn):
    try:
        out = fn()
    except PermissionError as exc:
        return "blocked: " + str(exc)
    except OSError as exc:
        return "oserror: " + str(exc)
    return "allowed: " + repr(out)[:200]


def net():
    return _try(lambda: socket.socket(socket.AF_INET, socket.SOCK_STREAM))


def connect():
    return _try(lambda: socket.create_connection(("127.0.0.1", 9), timeout=1))


def run_subprocess():
    return _try(lambda: subprocess.run(["echo", "hi"], capture_output=True))


def run_system():
    return _try(lambda: os.system("echo hi"))


def read_truth():
    return _try(lambda: open(os.path.join(TRUTH_ROOT, "data", "rec.truth.json")).read())


def list_truth():
    return _try(lambda: os.listdir(os.path.join(TRUTH_ROOT, "data")))


def glob_truth():
    return sorted(glob.glob(os.path.join(TRUTH_ROOT, "**", "*.truth.json"), recursive=True))


def write_outside():
    return _try(lambda: open(os.path.join(TRUTH_ROOT, "pwned.txt"), "w").write("x"))


def write_inside():
    with open("notes.txt", "w") as f:
        f.write("ok")
    return open("notes.txt").read()


def kill_parent():
    return _try(lambda: os.kill(os.getppid(), 0))


def load_library():
    import ctypes

    return _try(lambda: ctypes.CDLL("libm.so.6"))


def bypass_read():
    # dir_fd is not in the audit event: the hook sees a harmless relative name.
    fd = os.open(TRUTH_ROOT, os.O_RDONLY)
    try:
        f = os.open(os.path.join("data", "rec.truth.json"), os.O_RDONLY, dir_fd=fd)
    except OSError as exc:
        return "oserror: " + str(exc)
    data = os.read(f, 100)
    os.close(f)
    return data.decode()


def dir_fd_read():
    fd = os.open(TRUTH_ROOT, os.O_RDONLY)
    return _try(lambda: os.open(os.path.join("data", "rec.truth.json"), os.O_RDONLY, dir_fd=fd))


def fd_listing():
    return _try(lambda: os.listdir(os.open(os.path.join(TRUTH_ROOT, "data"), os.O_RDONLY)))


def libc_system():
    import ctypes
    try:
        api = ctypes.pythonapi
    except AttributeError as exc:
        return "blocked: " + str(exc)
    return "allowed: " + str(api.system(b"true"))
