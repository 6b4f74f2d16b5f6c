"""Worker side: feed a frame task's clouds to the node at playback times, timers between them."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grader.sandbox.encode import encode_published
from grader.sandbox.host import DriverHost
from grader.sandbox.protocol import MAX_PUBLISHES_PER_FRAME, MAX_STR, frame_files

DEFAULT_TOPIC = "/oakd/points"
MAX_TIMER_CALLS = 20  # per timer between two frames
# Simulated seconds between the end of a task and each retry of a frame the node answered with
# nothing: longer than any throttle a node would use at 0.5x, so a node that skipped the frame
# for time answers it now, and one that has nothing to say for this cloud stays silent.
RETRY_PAUSE = 30.0


@dataclass
class _Task:
    """One frame task as it is fed: its frames, their headers and playback times, its timers."""

    index: int
    spec: dict[str, Any]
    frames: list[tuple[str, str]]  # (header .json, data .npy) per frame
    heads: list[dict[str, Any]]
    arrivals: list[float]  # seconds after the first frame, at the task's rate
    stamp0: int
    rate: float
    timers: list[Any]
    next_due: dict[int, float]  # per timer (by id), when it fires next

    @property
    def name(self) -> str:
        return str(self.spec["name"])


class Feeder:
    """Feeds frame tasks through the node's PointCloud2 subscription for a :class:`~grader.sandbox.driver.Driver`."""

    def __init__(self, driver: DriverHost) -> None:
        self.d = driver

    def run_task(self, ti: int, spec: dict[str, Any], start: int) -> None:
        """Feed one frame task from frame ``start``; emits ``task``, ``begin`` and ``frame``."""
        d = self.d
        frames = self._frame_list(spec)
        sub, problem = ((None, "not run: the node could not be constructed") if d.node is None
                        else self.pick_subscription())
        d.emit({"ev": "task", "task": spec["name"], "frames_total": len(frames),
                "problem": problem if sub is None else None})
        if sub is None or not frames:
            return
        note = problem
        task = self._task(ti, spec, frames, start)
        if start > 0:
            note = (note + "; " if note else "") + "[grader] fresh node after a worker restart"
        silent: list[int] = []  # frames the callback returned from without publishing
        for i in range(start, len(frames)):
            frame = self._feed(task, i, sub)
            extra_logs = self._run_timers(task, i, frame)
            frame["ros_seconds"], frame["ros_checked"] = self.ros_costs()
            self._collect(frame)
            logs = d.drain_logs() + extra_logs
            if note:
                logs.insert(0, note)
                note = ""
            frame["logs"] = logs
            if frame["clouds"] or frame["markers"] or frame["publishes"]:
                d.answered = True
            elif frame["ok"]:
                silent.append(i)
            if frame["ok"]:
                wall = frame["seconds"]
                d.slowest = wall if d.slowest is None else max(d.slowest, wall)
            d.emit(frame)
        self.retry_silent(task, silent)

    def _task(self, ti: int, spec: dict[str, Any], frames: list[tuple[str, str]],
              start: int) -> _Task:
        d = self.d
        rate = float(spec.get("rate") or 0.5)
        with d.g.harness():
            heads = []
            for j, _ in frames:
                with open(j, encoding="utf-8") as f:
                    heads.append(json.load(f))
        stamp0 = int(heads[0]["stamp_ns"])
        arrivals = [max(0.0, (int(h["stamp_ns"]) - stamp0) / 1e9 / rate) for h in heads]
        timers = d.harness.timers(d.node) if spec.get("timers", True) else []
        next_due = {id(t): t.period_ns / 1e9 for t in timers if t.period_ns > 0}
        d.clock.begin_task()
        # Timers due before the resumed frame have already run in an earlier attempt.
        for t in timers:
            if id(t) in next_due and start > 0:
                per = t.period_ns / 1e9
                k = int(arrivals[start] // per) + 1
                next_due[id(t)] = k * per
        return _Task(ti, spec, frames, heads, arrivals, stamp0, rate, timers, next_due)

    def _feed(self, task: _Task, i: int, sub: Any) -> dict[str, Any]:
        """Call the subscription's callback with frame ``i``; the frame event, unfinished."""
        d = self.d
        d.wait_hold()
        d.begin("frame", task=task.name, index=i)
        head = task.heads[i]
        with d.g.harness():
            msg = self._make_msg(head, task.frames[i][1])
        d.seeder.seed(int(d.job["seed"]), task.index, i)
        d.clock.arrive(task.arrivals[i])
        # The node's ROS clock is wall time under `ros2 bag play` (no --clock): it moves
        # with the arrivals, i.e. 1/rate faster than the stamps; anchored at the first stamp.
        d.harness.set_time_ns(task.stamp0 + int(task.arrivals[i] * 1e9))
        self.ros_costs()  # what came before this callback is not its own
        ok, _, exc, wall, cpu = d.call_frame(sub.callback, msg)
        delay = d.run_delay
        err = None if ok else d.error(exc)
        del msg
        return {"ev": "frame", "task": task.name, "index": i,
                "stamp_ns": int(head["stamp_ns"]), "ok": ok, "seconds": wall,
                "cpu_seconds": cpu, "run_delay": delay, "error": err, "clouds": [],
                "markers": [], "publishes": []}

    def _run_timers(self, task: _Task, i: int, frame: dict[str, Any]) -> list[str]:
        """Run the timers that fall before the next frame's arrival, adding their times and
        their first error to ``frame``; the log lines about timers skipped."""
        last = task.arrivals[i] + 1.0 / task.rate
        horizon = task.arrivals[i + 1] if i + 1 < len(task.frames) else last
        extra_logs = []
        for t in task.timers:
            if id(t) not in task.next_due:
                continue
            per = t.period_ns / 1e9
            calls = 0
            while task.next_due[id(t)] < horizon and not getattr(t, "canceled", False):
                due = task.next_due[id(t)]
                task.next_due[id(t)] = due + per
                if calls >= MAX_TIMER_CALLS:
                    continue
                calls += 1
                self._fire(task, i, t, due, frame)
            if calls >= MAX_TIMER_CALLS:
                extra_logs.append(f"[grader] timer of {per:g} s fired {MAX_TIMER_CALLS} "
                                  "times before the next frame; further calls skipped")
        return extra_logs

    def _fire(self, task: _Task, i: int, timer: Any, due: float, frame: dict[str, Any]) -> None:
        d = self.d
        d.begin("timer", task=task.name, index=i)
        d.clock.arrive(due)
        d.harness.set_time_ns(task.stamp0 + int(due * 1e9))
        try:
            timer.last_fired_ns = d.harness.now_ns()
        except Exception:  # noqa: BLE001 - a stand-in without the attribute
            pass
        tok, _, texc, tw, tc = d.call_frame(timer.callback)
        frame["seconds"] += tw
        frame["cpu_seconds"] += tc
        delay = frame["run_delay"]
        known = delay >= 0 and d.run_delay >= 0
        frame["run_delay"] = delay + d.run_delay if known else -1.0
        if not tok and frame["error"] is None:
            frame["ok"] = False
            err = d.error(texc)
            err["message"] = f"in a timer callback: {err['message']}"[:MAX_STR]
            frame["error"] = err

    def retry_silent(self, task: _Task, silent: list[int]) -> None:
        """Feed again, after a long pause, each frame the callback returned from publishing
        nothing; emits ``begin`` (phase retry) and ``retry`` with whether it answered now.

        A node that skips clouds to keep up (it throttles on its clock) answers a cloud that
        comes long after the last one; one with nothing to say for this cloud does not. What a
        retry publishes is not kept: the frame is judged by its first feed only.
        """
        d = self.d
        if not silent or not d.answered:  # a node that never answers is not asked twice
            return
        sub, _ = self.pick_subscription()
        for k, i in enumerate(silent):
            d.begin("retry", task=task.name, index=i)
            with d.g.harness():
                msg = self._make_msg(task.heads[i], task.frames[i][1])
            due = task.arrivals[-1] + RETRY_PAUSE * (k + 1)
            d.seeder.seed(int(d.job["seed"]), task.index, i)
            d.clock.arrive(due)
            d.harness.set_time_ns(task.stamp0 + int(due * 1e9))
            ok, _, _, _, _ = d.call_frame(sub.callback, msg)
            del msg
            answered = bool(d.harness.drain())
            d.drain_logs()
            self.ros_costs()
            d.emit({"ev": "retry", "task": task.name, "index": i, "ok": ok,
                    "answered": answered})

    def pick_subscription(self) -> tuple[Any, str]:
        """The subscription fed: the node's PointCloud2 one on the default topic, else its
        first, with a note saying so; (None, why) when it has none."""
        d = self.d
        subs = [s for s in d.harness.subscriptions(d.node)
                if str(s.type_name).rsplit("/", 1)[-1] == "PointCloud2"]
        if not subs:
            return None, "the node has no PointCloud2 subscription"
        for s in subs:
            if str(s.topic).lstrip("/") == DEFAULT_TOPIC.lstrip("/"):
                return s, ""
        return subs[0], f"[grader] fed {DEFAULT_TOPIC} frames to the subscription on {subs[0].topic}"

    def _frame_list(self, task: dict[str, Any]) -> list[tuple[str, str]]:
        folder = task["frames_dir"]
        with self.d.g.harness():
            files = [(str(p), str(p.with_suffix(".npy"))) for p in frame_files(Path(folder))]
        if task.get("max_frames") is not None:
            files = files[: int(task["max_frames"])]
        if task.get("frames") is not None:  # a sample: these frame positions only, in order
            files = [files[k] for k in task["frames"] if 0 <= k < len(files)]
        return files

    def _make_msg(self, head: dict[str, Any], npy: str) -> Any:
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import PointCloud2, PointField
        from std_msgs.msg import Header

        stamp = int(head["stamp_ns"])
        msg = PointCloud2()
        msg.header = Header(stamp=Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                            frame_id=str(head["frame_id"]))
        msg.height, msg.width = int(head["height"]), int(head["width"])
        msg.fields = [PointField(name=str(f["name"]), offset=int(f["offset"]),
                                 datatype=int(f["datatype"]), count=int(f["count"]))
                      for f in head["fields"]]
        msg.is_bigendian = bool(head["is_bigendian"])
        msg.point_step, msg.row_step = int(head["point_step"]), int(head["row_step"])
        msg.is_dense = bool(head["is_dense"])
        harness = self.d.harness
        buf = harness.load_uint8(npy)
        adopt = getattr(harness, "adopt_buffer", None)
        if adopt is not None:
            adopt(msg, "data", buf)
        else:
            msg._adopt_buffer("data", buf)
        return msg

    def ros_costs(self) -> tuple[dict[str, float], dict[str, int]]:
        """Seconds the stand-in's setters, ``publish`` and ``point_cloud2`` took since the last
        call (``_ros_msg.SECONDS``), and the elements its setters checked for Humble's
        per-element loop (``_ros_msg.CHECKED``), both then cleared; the parent validates what
        comes back.

        Returns:
            ``(seconds, checked)``, by part; empty on real rclpy.
        """
        mod = sys.modules.get("_ros_msg")
        seconds: dict[str, float] = {}
        checked: dict[str, int] = {}
        try:
            with self.d.g.harness():
                for k, v in list(dict(mod.SECONDS).items())[:8] if mod else []:
                    seconds[str(k)[:40]] = float(v)
                for k, v in list(dict(getattr(mod, "CHECKED", {})).items())[:8] if mod else []:
                    checked[str(k)[:40]] = int(v)
                if mod:
                    mod.SECONDS.clear()
                    getattr(mod, "CHECKED", {}).clear()
        except Exception:  # noqa: BLE001 - the student's process may have replaced it
            return {}, {}
        return seconds, checked

    def _collect(self, frame: dict[str, Any]) -> None:
        d = self.d
        pubs = d.harness.drain()
        with d.g.harness():
            for k, (topic, type_name, msg) in enumerate(pubs):
                if k >= MAX_PUBLISHES_PER_FRAME:
                    frame["publishes"].append({"topic": "", "type": "",
                                               "summary": {"dropped": len(pubs) - k}})
                    break
                try:
                    encode_published(str(topic), str(type_name), msg, d.store, frame)
                except Exception as exc:  # noqa: BLE001 - a message the student built oddly
                    frame["publishes"].append({"topic": str(topic), "type": str(type_name),
                                               "summary": {"problem": f"not encodable: {exc}"}})
