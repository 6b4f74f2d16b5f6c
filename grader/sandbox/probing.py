"""Worker side: call the skeleton's methods (probes) on the node's pipeline, module or node."""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from typing import Any

import numpy as np

from grader.sandbox.encode import encode_value
from grader.sandbox.host import DriverHost


class Prober:
    """Finds and calls each probe's method for a :class:`~grader.sandbox.driver.Driver`, and encodes what it returns."""

    def __init__(self, driver: DriverHost) -> None:
        self.d = driver
        self._built: dict[str, tuple[Any, str]] = {}

    def run(self, pi: int, spec: dict[str, Any]) -> None:
        """Run one probe; emits ``begin`` and ``probe``."""
        d = self.d
        d.begin("probe", probe=spec["name"], index=pi)
        ev: dict[str, Any] = {"ev": "probe", "name": spec["name"], "index": pi, "method": "",
                              "ok": False, "value": None, "error": None, "seconds": 0.0,
                              "note": ""}
        fn, how, ev["method"] = self._find(spec)
        if fn is None:
            ev["error"] = {"kind": "missing", "message": "none of "
                           f"{', '.join(spec['methods'])} found on the {spec.get('target')}",
                           "traceback": []}
            ev["note"] = "not called"
            d.emit(ev)
            return
        ok, value, exc, wall, failures = self._call(fn, spec)
        ev["seconds"] = wall
        ev["note"] = f"called {ev['method']} on {how}"
        if failures:
            first = failures[0]
            ev["note"] += (f"; {len(failures)} of {len(spec['calls'])} calls raised, first: "
                           f"{type(first).__name__}: {str(first)[:200]}")
        if ok:
            eok, enc, eexc, _, _ = d.call(encode_value, value, d.store)
            if eok:
                ev["ok"], ev["value"] = True, enc
            else:
                ev["error"] = d.error(eexc)
                ev["error"]["message"] = f"return value not encodable: {ev['error']['message']}"
        else:
            ev["error"] = d.error(exc)
        d.drain_logs()
        d.harness.drain()
        d.emit(ev)

    def _find(self, spec: dict[str, Any]) -> tuple[Any, str, str]:
        """The first of the probe's methods on its targets, in order: (function, where, name)."""
        for target, where in self._targets(spec.get("target", "pipeline"), spec["methods"]):
            for m in spec["methods"]:
                cand = getattr(target, m, None) if not isinstance(target, type(sys)) else (
                    vars(target).get(m))
                if callable(cand):
                    return cand, _where(target, cand, where), m
        return None, "", ""

    def _call(self, fn: Any, spec: dict[str, Any]
              ) -> tuple[bool, Any, BaseException | None, float, list[BaseException]]:
        d = self.d
        args = [self._decode_arg(a) for a in spec.get("args", [])]
        kwargs = {k: self._decode_arg(v) for k, v in spec.get("kwargs", {}).items()}
        d.seeder.seed(int(spec.get("seed", 0)))
        failures: list[BaseException] = []
        if spec.get("calls") is not None:
            # Many calls in one probe (e.g. 1,000 scalar rgb_to_hsv calls): one failed call
            # gives None in its place instead of failing the whole probe.
            calls = [[self._decode_arg(a) for a in c] for c in spec["calls"]]

            def many() -> list[Any]:
                out: list[Any] = []
                for c in calls:
                    try:
                        out.append(fn(*c, **kwargs))
                    except Exception as e:  # noqa: BLE001 - the student's error, recorded
                        failures.append(e)
                        out.append(None)
                return out

            ok, value, exc, wall, _ = d.call(many)
        else:
            ok, value, exc, wall, _ = d.call(fn, *args, **kwargs)
        return ok, value, exc, wall, failures

    # -- where the methods are ------------------------------------------------------------
    def pipeline_object(self) -> Any:
        """The node's pipeline object (its ``pipeline`` or the attribute of the job's pipeline
        class), or None."""
        n = self.d.node
        pname = self.d.job.get("pipeline_class")
        if n is not None:
            p = getattr(n, "pipeline", None)
            if p is not None and (not pname or type(p).__name__ == pname):
                return p
            if pname:
                for v in list(vars(n).values()) if hasattr(n, "__dict__") else []:
                    if type(v).__name__ == pname:
                        return v
            if p is not None:
                return p
        return None

    def _pipeline_module(self) -> Any:
        d = self.d
        name = d.job.get("pipeline_module")
        if name and d.module is not None and name != d.module.__name__:
            ok, mod, _, _, _ = d.call(importlib.import_module, name)
            return mod if ok else None
        return d.module

    def _build_pipeline(self, methods: list[str]) -> tuple[Any, str]:
        d = self.d
        mod = self._pipeline_module()
        if mod is None:
            return None, "no module"
        pname = d.job.get("pipeline_class")
        if pname:
            cands = [getattr(mod, pname, None)]
        else:
            classes = [c for c in d.module_classes(mod) if "config" not in c.__name__.lower()]
            named = [c for c in classes if "pipeline" in c.__name__.lower()]
            having = [c for c in classes if any(callable(getattr(c, m, None)) for m in methods)]
            cands = [c for c in named if c in having] or having or named
        cls = cands[0] if cands else None
        if not inspect.isclass(cls):
            return None, "no pipeline class"
        if cls.__name__ in self._built:
            return self._built[cls.__name__]
        cfgc = getattr(mod, "PipelineConfig", None) or getattr(d.module, "PipelineConfig", None)
        result: tuple[Any, str] = (None, f"{cls.__name__} could not be constructed")
        if inspect.isclass(cfgc):
            ok, cfg, _, _, _ = d.call(cfgc)
            if ok:
                ok, obj, _, _, _ = d.call(cls, cfg)
                if ok:
                    result = (obj, f"{cls.__name__}(PipelineConfig())")
        if result[0] is None:
            ok, obj, _, _, _ = d.call(cls)
            if ok:
                result = (obj, f"{cls.__name__}()")
        self._built[cls.__name__] = result
        return result

    def _targets(self, kind: str, methods: list[str]) -> list[tuple[Any, str]]:
        d = self.d
        out: list[tuple[Any, str]] = []
        if kind == "pipeline":
            p = self.pipeline_object()
            if p is not None:
                out.append((p, "the node's pipeline"))
            else:
                built = self._build_pipeline(methods)
                if built[0] is not None:
                    out.append(built)
            if d.node is not None:
                out.append((d.node, "the node"))
            if d.module is not None:
                out.append((d.module, "module function"))
        elif kind == "node":
            if d.node is not None:
                out.append((d.node, "the node"))
        elif kind == "module":
            if d.module is not None:
                out.append((d.module, "module function"))
            pm = self._pipeline_module()
            if pm is not None and pm is not d.module:
                out.append((pm, "pipeline-module function"))
        if kind in ("module", "pipeline"):
            out += self._helper_targets([t for t, _ in out])
        return out

    def _helper_targets(self, seen: list[Any]) -> list[tuple[Any, str]]:
        """The sibling modules the node imports that define the skeleton's helpers."""
        out = []
        for name in self.d.job.get("helper_modules") or []:
            mod = sys.modules.get(name)
            if mod is None:
                ok, mod, _, _, _ = self.d.call(importlib.import_module, name)
                mod = mod if ok else None
            if mod is not None and all(mod is not s for s in seen):
                out.append((mod, f"module function of {name}"))
        return out

    def _decode_arg(self, v: Any) -> Any:
        if isinstance(v, dict):
            if "__npy__" in v:
                with self.d.g.harness():
                    path = os.path.join(self.d.job["jobdir"], "probes",
                                        os.path.basename(v["__npy__"]))
                    return np.load(path, allow_pickle=False)
            if "__array__" in v:  # a small array sent inline (protocol.encode_probe_args)
                return np.asarray(v["__array__"], dtype=np.dtype(str(v.get("dtype", "float64"))))
            if "__tuple__" in v:
                return tuple(self._decode_arg(x) for x in v["__tuple__"])
            return {k: self._decode_arg(x) for k, x in v.items()}
        if isinstance(v, list):
            return [self._decode_arg(x) for x in v]
        return v


def _where(target: Any, fn: Any, where: str) -> str:
    """Where a probed function was found, naming its own module when another one imported it
    (``from .pipeline import rgb_to_hsv`` puts pipeline's function in the node's module)."""
    if not isinstance(target, type(sys)):
        return where
    own = getattr(fn, "__module__", None)  # a plain function's; a str or it is not believed
    if isinstance(own, str) and own and own != target.__name__:
        return f"module function of {own[:200]}, imported by {target.__name__}"
    return where
