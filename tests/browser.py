"""Drive headless Chromium over its DevTools pipe: load a file, log errors and requests, screenshot."""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import struct
import subprocess
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-default-apps", "--mute-audio",
         "--remote-debugging-pipe"]


@dataclass
class PageLoad:
    """What one page load showed: console errors, exceptions, requests, the screenshot."""

    console_errors: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    log_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)  # every URL the page asked for
    failed: list[str] = field(default_factory=list)
    png: bytes = b""
    title: str = ""
    text: str = ""
    scroll_width: int = 0  # the document's width: above the viewport's means sideways scrolling
    viewport_width: int = 0

    def off_file(self, own: str) -> list[str]:
        """Requests for anything other than the page itself (and inline data: URLs)."""
        return [u for u in self.requests if u != own and not u.startswith("data:")]


class Chromium:
    """A headless Chromium with one page, spoken to over --remote-debugging-pipe (fd 3/4)."""

    def __init__(self, width: int = 1000, height: int = 1400):
        self.profile = tempfile.mkdtemp(prefix="grader-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds() -> None:  # child: DevTools reads fd 3 and writes fd 4
            a, b = os.dup(to_child_r), os.dup(from_child_w)  # the pipes may sit on 3 or 4
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={self.profile}",
             f"--window-size={width},{height}", "about:blank"],
            close_fds=False, preexec_fn=fds,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []
        self.session = None
        targets = self.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", targetId=page["targetId"],
                                 flatten=True, session=False)["sessionId"]
        for domain in ("Runtime", "Log", "Network", "Page"):
            self.call(f"{domain}.enable")

    def _send(self, msg: dict) -> None:
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")

    def _read(self, timeout: float) -> dict | None:
        end = time.monotonic() + timeout
        while b"\0" not in self._buf:
            left = end - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self._from_child], [], [], left)
            if not ready:
                return None
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe: "
                                   + (self.proc.stderr.read(2000).decode(errors="replace")
                                      if self.proc.poll() is not None else ""))
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, timeout: float = 30.0, session: bool = True, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session and self.session:
            msg["sessionId"] = self.session
        self._send(msg)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = self._read(end - time.monotonic())
            if got is None:
                break
            if got.get("id") == self._id:
                if "error" in got:
                    raise RuntimeError(f"{method}: {got['error']}")
                return got.get("result", {})
            self.events.append(got)
        raise TimeoutError(f"{method}: no answer in {timeout} s")

    def drain(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            got = self._read(max(0.0, end - time.monotonic()))
            if got is None:
                return
            self.events.append(got)

    def load(self, path: Path, width: int = 1000, scale: float = 1.0) -> PageLoad:
        """Open a local file, wait for it to load and settle, and take a full-page screenshot."""
        url = Path(path).resolve().as_uri()
        self.events.clear()
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=900,
                  deviceScaleFactor=1, mobile=width < 600)
        self.call("Page.navigate", url=url)
        end = time.monotonic() + 30
        while time.monotonic() < end and not any(
                e.get("method") == "Page.loadEventFired" for e in self.events):
            self.drain(0.1)
        self.drain(0.25)  # late console messages and requests
        out = PageLoad()
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert", "warning"):
                out.console_errors.append(" ".join(str(a.get("value", a.get("description")))
                                                   for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                out.exceptions.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") in ("error", "warning"):
                out.log_errors.append(p["entry"].get("text", "") + " " + p["entry"].get("url", ""))
            elif m == "Network.requestWillBeSent":
                out.requests.append(p["request"]["url"])
            elif m == "Network.loadingFailed":
                out.failed.append(p.get("errorText", ""))
        ev = self.call("Runtime.evaluate", expression="JSON.stringify([document.title, "
                       "document.body ? document.body.innerText : '', "
                       "document.documentElement.scrollWidth, window.innerWidth])",
                       returnByValue=True)
        out.title, out.text, out.scroll_width, out.viewport_width = json.loads(
            ev["result"]["value"])
        size = self.call("Page.getLayoutMetrics")["cssContentSize"]
        clip = {"x": 0, "y": 0, "width": size["width"], "height": min(size["height"], 12000),
                "scale": scale}
        shot = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                         clip=clip)
        out.png = base64.b64decode(shot["data"])
        return out

    def pixel_stats(self, png: bytes) -> dict:
        """Decode a PNG in the browser (a canvas) and count its colours and its ink.

        Used where Pillow is not installed; needs no network (a data: URL on about:blank).
        """
        self.call("Page.navigate", url="about:blank")
        self.drain(0.3)
        js = """
        new Promise((ok, bad) => {
          const im = new Image();
          im.onerror = () => bad('not an image');
          im.onload = () => {
            const c = document.createElement('canvas');
            c.width = im.width; c.height = im.height;
            const g = c.getContext('2d'); g.drawImage(im, 0, 0);
            const d = g.getImageData(0, 0, c.width, c.height).data;
            const n = c.width * c.height, step = Math.max(1, Math.floor(n / 200000));
            const seen = new Set(); const bg = [d[0], d[1], d[2]]; let ink = 0, tot = 0;
            for (let i = 0; i < n; i += step) {
              const k = 4 * i;
              seen.add((d[k] << 16) | (d[k + 1] << 8) | d[k + 2]);
              if (Math.abs(d[k] - bg[0]) + Math.abs(d[k + 1] - bg[1]) + Math.abs(d[k + 2] - bg[2]) > 60) ink++;
              tot++;
            }
            ok(JSON.stringify({width: c.width, height: c.height, colours: seen.size, ink: ink / tot}));
          };
          im.src = 'data:image/png;base64,""" + base64.b64encode(png).decode() + """';
        })"""
        ev = self.call("Runtime.evaluate", expression=js, awaitPromise=True, returnByValue=True)
        return json.loads(ev["result"]["value"])

    def close(self) -> None:
        try:
            self.call("Browser.close", session=False, timeout=5)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self.profile, ignore_errors=True)


def png_pixels(data: bytes) -> np.ndarray:
    """Decode an 8-bit RGB/RGBA, non-interlaced PNG (what Chromium writes) to (H, W, 3).

    Pillow decodes it when installed; otherwise a small decoder here does (slow on big images:
    take screenshots at a reduced scale).
    """
    try:
        import io

        from PIL import Image

        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    except ImportError:
        pass
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, hdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, ctype, _, _, interlace = hdr
    assert depth == 8 and ctype in (2, 6) and interlace == 0, hdr
    ch = 3 if ctype == 2 else 4
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * ch)
    out = np.zeros((h, w * ch), np.int32)
    prev = np.zeros(w * ch, np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        if f == 0:
            cur = line
        elif f == 1:
            cur = (np.cumsum(line.reshape(w, ch), axis=0) & 255).reshape(-1).astype(np.int32)
        elif f == 2:
            cur = (line + prev) & 255
        else:
            cur = np.zeros_like(line)
            for x in range(w * ch):
                a = cur[x - ch] if x >= ch else 0
                b = prev[x]
                c = prev[x - ch] if x >= ch else 0
                if f == 1:
                    pred = a
                elif f == 3:
                    pred = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + pred) & 255
        out[y] = cur
        prev = cur
    return out.reshape(h, w, ch)[:, :, :3].astype(np.uint8)
