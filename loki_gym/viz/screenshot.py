"""A screenshot of a rerun recording as rerun's own web viewer draws it, in headless Chromium.

    loki screenshot out/play.rrd docs/img/viewer_play.png

Serves the recording with the `rerun` CLI (`--serve-web`), opens the viewer in Chromium
(headless, software WebGL: no GPU or display needed), waits for it to draw and saves a PNG
through the DevTools protocol (a plain `chromium --screenshot` fires before the viewer's wasm
has loaded and captures a blank page). Needs a `chromium` on the PATH and `websocket-client`
(`pip install loki-gym[screenshots]`).
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def find_browser() -> str | None:
    """The path of a Chromium-family browser, or None."""
    return next((path for name in BROWSERS if (path := shutil.which(name))), None)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(url: str, seconds: float) -> str:
    deadline = time.monotonic() + seconds
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return response.read().decode()
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"nothing answered at {url} in {seconds:.0f} s") from None
            time.sleep(0.5)


#: The first bytes of a PNG file: the one kind of file a screenshot replaces.
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def screenshot(recording: str | Path, out: str | Path, wait: float = 45.0, size=(1600, 1000)) -> Path:
    """Open `recording` in rerun's web viewer in headless Chromium, wait `wait` seconds for it to
    draw, and write the PNG to `out` (written whole)."""
    from loki_gym.writing import check_file_writable, staged_file

    check_file_writable(out, "PNG image", PNG_MAGIC, ValueError)
    recording = Path(recording).resolve()
    if not recording.is_file():
        raise ValueError(f"{recording}: no such recording")
    browser = find_browser()
    if browser is None:
        raise FileNotFoundError(
            f"no Chromium found (looked for {', '.join(BROWSERS)}); install it, e.g. `apt install chromium`"
        )
    web, grpc, devtools = _free_port(), _free_port(), _free_port()
    profile = tempfile.mkdtemp(prefix="loki-chromium-")
    processes = []
    try:
        processes.append(_serve(recording, web, grpc))
        _wait_for(f"http://127.0.0.1:{web}/", 60)
        processes.append(_headless(browser, size, devtools, profile))
        source = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
        png = _capture(devtools, f"http://127.0.0.1:{web}/?url={source}&renderer=webgl", wait)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with staged_file(out, ValueError, "PNG image", PNG_MAGIC) as staging:
            staging.write_bytes(png)
        return out.resolve()
    finally:
        for process in processes:  # each leads its own process group: end it with its children
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _serve(recording: Path, web: int, grpc: int) -> subprocess.Popen:
    """rerun serving `recording` to its web viewer on port `web`."""
    rerun = Path(sys.executable).with_name("rerun")
    command = [str(rerun), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc), str(recording)]
    return subprocess.Popen(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the `rerun` wrapper starts the viewer's binary: end both
    )


def _headless(browser: str, size, devtools: int, profile: str) -> subprocess.Popen:
    """Headless Chromium drawing WebGL in software, driven through DevTools on `devtools`."""
    command = [
        browser,
        "--headless=new",
        "--no-sandbox",
        "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader",
        f"--window-size={size[0]},{size[1]}",
        f"--remote-debugging-port={devtools}",
        f"--user-data-dir={profile}",
        "about:blank",
    ]
    return subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )


def _capture(devtools: int, url: str, wait: float) -> bytes:
    """Open `url` in the browser's page, wait `wait` seconds, and return its PNG."""
    import websocket

    pages = json.loads(_wait_for(f"http://127.0.0.1:{devtools}/json", 60))
    page = next(p for p in pages if p.get("type") == "page")
    ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
    calls = iter(range(1, 1_000_000))

    def call(method: str, **params) -> dict:
        ident = next(calls)
        ws.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            message = json.loads(ws.recv())
            if message.get("id") == ident:
                return message.get("result", {})

    try:
        call("Page.navigate", url=url)
        time.sleep(wait)
        return base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
    finally:
        ws.close()
