"""Why a worker ended, as the student's error: its kind, its words, the line it was stuck on."""

from __future__ import annotations

import signal
from pathlib import Path

from grader.evidence import StudentError
from grader.sandbox.events import Events
from grader.sandbox.outputs import text_of
from grader.sandbox.sources import Sources
from grader.sandbox.watch import Death


def death_error(death: Death, events: Events, sources: Sources, fault_dump: Path,
                submission_seconds: float) -> StudentError:
    """The error to charge for a worker that died or was stopped.

    Args:
        death: How it ended.
        events: What it was doing then (``running``, ``fatal``, ``exit_call``).
        sources: The submission's files, to quote the line it was stuck on.
        fault_dump: Its faulthandler dump (written when the parent stopped a hang).
        submission_seconds: The whole run's time limit.

    Returns:
        The error, located where it can be: the faulthandler's innermost submission line (for a
        hang, the loop that holds it), or the line of an ``os._exit`` call.
    """
    reason, rc = death.reason, death.rc
    where = sources.fault_location(fault_dump)
    running = events.running
    what = running["phase"] if running else "the run"
    if reason == "timeout":
        err = StudentError("timeout", f"{what} did not finish within "
                                      f"{running['limit']:g} s; the worker was killed")
    elif reason == "submission":
        err = StudentError("timeout", f"the whole run exceeded {submission_seconds:g} s")
    elif reason == "hung-exit":
        err = StudentError("killed", "the worker did not exit after finishing")
    elif events.fatal is not None:
        err = StudentError("crash", f"the worker failed after student code ran: "
                                    f"{text_of(events.fatal.get('message'))}")
    elif rc is not None and rc < 0:
        err = _signal_error(-rc)
    else:
        err = StudentError("exit", f"the process exited with code {rc}")
        if events.exit_call is not None:
            ec = events.exit_call
            err.message = f"os._exit({ec.get('code')}) ended the process"
            where = (ec.get("file"), ec.get("line")) if ec.get("file") else where
    if where and where[0]:
        err.file, err.line = where[0], where[1]
        err.text = sources.line(where[0], where[1])
        if reason in ("timeout", "submission"):
            sources.at_loop(err)
    return err


def _signal_error(sig: int) -> StudentError:
    if sig == signal.SIGKILL:
        return StudentError("memory", "the process was killed (SIGKILL; out of memory?)")
    if sig == signal.SIGXCPU:
        return StudentError("timeout", "the CPU-time limit was exceeded")
    if sig == signal.SIGXFSZ:
        return StudentError("crash", "the file-size limit was exceeded")
    return StudentError("crash", f"the process crashed ({_signame(sig)})")


def _signame(sig: int) -> str:
    try:
        return signal.Signals(sig).name
    except ValueError:
        return f"signal {sig}"
