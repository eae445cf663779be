#!/usr/bin/env python3
"""The live monitor in a real browser: headless Chromium (Debian's package) drives the page of
`sflm run --monitor` during a --realtime simulated pass whose valves go to a serial board on a
socat pseudo-terminal pair, and the board's frames say what the valves were sent.

    monitor_browser.py [--sflm target/release/sflm] [--out DIR]

It opens the page with the token the run printed, waits for the picture and the nozzle bar,
takes a screenshot (DIR/monitor.png: the overlay and the nozzle bar must show), then presses
master all-on, master off, master auto, nozzle 10 "on" and nozzle 1 "off", and for each reads
the first valve frame that shows it: each must arrive within 100 ms of the press. A command
sent without the token from the page must be refused (401) and change nothing. After the
presses: DIR/monitor-overrides.png (the whole page) and DIR/monitor-phone.png (its first
screen at one device pixel per CSS pixel, the README's picture). The run must
end cleanly and its report list the commands. Prints each latency; exits 1 on any failure.

Talks to Chromium over the DevTools protocol (package websocket-client); the board decodes
frames with soak_board.py's decoder (docs/VALVES.md).
"""

import argparse
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tty
import urllib.request
from base64 import b64decode

import websocket

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from soak_board import StreamDecoder  # noqa: E402

LIMIT_S = 0.100
NOZZLES = 10
ALL = (1 << NOZZLES) - 1


class Frames:
    """What the board received: (arrival, mask) in order; the counters StreamDecoder keeps."""

    def __init__(self):
        self.lock = threading.Lock()
        self.frames = []
        self.bytes = self.skipped_bytes = self.rejected = 0

    def frame(self, buf, t):
        count, mode = buf[2], buf[3]
        payload = bytes(buf[4:-2])
        mask = int.from_bytes(payload, "little") if mode == 0 else sum(1 << i for i, d in enumerate(payload) if d)
        with self.lock:
            self.frames.append((t, mask, count))

    def reject(self, _reason):
        self.rejected += 1

    def since(self, t0):
        with self.lock:
            return [f for f in self.frames if f[0] >= t0]

    def last(self):
        with self.lock:
            return self.frames[-1] if self.frames else None


def read_board(path, frames, stop):
    fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    decoder = StreamDecoder(frames)
    while not stop.is_set():
        r, _, _ = select.select([fd], [], [], 0.05)
        if not r:
            continue
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        decoder.feed(data, time.monotonic())
    os.close(fd)


class Cdp:
    """One page target over the DevTools protocol."""

    def __init__(self, ws_url):
        self.ws = websocket.create_connection(ws_url, timeout=30)
        self.next_id = 0

    def call(self, method, **params):
        self.next_id += 1
        me = self.next_id
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == me:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def eval(self, expression):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expression, what, timeout_s=20.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.eval(expression):
                return
            time.sleep(0.05)
        raise RuntimeError(f"timed out waiting for {what}")

    def screenshot(self, path, **clip):
        if clip:
            data = self.call("Page.captureScreenshot", format="png", clip=dict(x=0, y=0, scale=1, **clip))["data"]
        else:
            data = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"]
        with open(path, "wb") as f:
            f.write(b64decode(data))


def press(cdp, frames, selector, wanted, what, results):
    """Clicks `selector` and waits for the first valve frame whose mask satisfies `wanted`."""
    before = frames.last()
    t0 = time.monotonic()
    clicked = cdp.eval(f"(() => {{ const b = document.querySelector({json.dumps(selector)}); "
                       f"if (!b || b.disabled) return false; b.click(); return true; }})()")
    if not clicked:
        raise RuntimeError(f"{what}: no enabled button {selector}")
    end = t0 + 2.0
    while time.monotonic() < end:
        for t, mask, _ in frames.since(t0):
            if wanted(mask):
                ms = 1e3 * (t - t0)
                results.append((what, ms))
                print(f"  {what}: the valves showed it {ms:.1f} ms after the press "
                      f"(mask before {before[1] if before else None:#05x}, after {mask:#05x})")
                if t - t0 > LIMIT_S:
                    raise RuntimeError(f"{what}: {ms:.1f} ms > {1e3 * LIMIT_S:.0f} ms")
                return
        time.sleep(0.002)
    raise RuntimeError(f"{what}: no valve frame showed it within 2 s (last {frames.last()})")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--sflm", default=os.path.join(here, "..", "target", "release", "sflm"))
    ap.add_argument("--out", default=os.path.join(here, "..", "target", "monitor-browser"))
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    work = tempfile.mkdtemp(prefix="sflm-browser-")
    procs = []
    stop = threading.Event()
    results = []
    ok = False
    try:
        near, far = os.path.join(work, "sflm-pty"), os.path.join(work, "board-pty")
        socat = subprocess.Popen(["socat", f"pty,raw,echo=0,link={near}", f"pty,raw,echo=0,link={far}"],
                                 stderr=subprocess.DEVNULL)
        procs.append(socat)
        end = time.monotonic() + 10
        while not (os.path.exists(near) and os.path.exists(far)):
            if time.monotonic() > end:
                raise RuntimeError("socat made no pty pair")
            time.sleep(0.01)
        frames = Frames()
        board = threading.Thread(target=read_board, args=(far, frames, stop), daemon=True)
        board.start()

        report = os.path.join(args.out, "report")
        shutil.rmtree(report, ignore_errors=True)
        # 20 m at 0.8 m/s: 25 s, time for the browser to start and the presses.
        sflm = subprocess.Popen([args.sflm, "run", "--input", "sim", "--realtime", "--speed", "0.8",
                                 "--monitor", "127.0.0.1:0", "--output", f"serial:{near}", "-q",
                                 "--report", report],
                                stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        procs.append(sflm)
        url = None
        stderr_lines = []
        while url is None:
            line = sflm.stderr.readline()
            if not line:
                raise RuntimeError("sflm ended before it printed the monitor's address:\n" + "".join(stderr_lines))
            stderr_lines.append(line)
            m = re.search(r"(http://\S+/\?token=[0-9a-f]{32})", line)
            if m:
                url = m.group(1)
        threading.Thread(target=lambda: stderr_lines.extend(sflm.stderr), daemon=True).start()
        base = url.split("/?")[0]
        print(f"sflm serves {base}")

        profile = os.path.join(work, "chromium")
        chromium = subprocess.Popen([args.chromium, "--headless=new", "--no-sandbox", "--disable-gpu",
                                     "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                                     "--remote-debugging-port=0", f"--user-data-dir={profile}",
                                     "about:blank"],
                                    stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        procs.append(chromium)
        devtools = None
        end = time.monotonic() + 30
        while devtools is None and time.monotonic() < end:
            line = chromium.stderr.readline()
            if not line:
                raise RuntimeError("chromium ended before it opened its DevTools port")
            m = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
            if m:
                devtools = int(m.group(1))
        threading.Thread(target=lambda: [None for _ in chromium.stderr], daemon=True).start()
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json/list", timeout=10))
        page = next(t for t in targets if t["type"] == "page")
        cdp = Cdp(page["webSocketDebuggerUrl"])
        cdp.call("Page.enable")
        cdp.call("Runtime.enable")
        # A phone: 412 CSS pixels wide, twice as many device pixels.
        cdp.call("Emulation.setDeviceMetricsOverride", width=412, height=1400, deviceScaleFactor=2, mobile=True)
        cdp.call("Page.navigate", url=url)
        cdp.wait("document.readyState === 'complete'", "the page to load")
        cdp.wait("document.getElementById('access').textContent === 'control'", "the page to accept the token")
        cdp.wait(f"document.querySelectorAll('#bar .seg').length === {NOZZLES}", "the nozzle bar")
        cdp.wait("document.getElementById('picture').naturalWidth > 0", "the first picture")
        # Some nozzles open on the bar (the canopy starts after a few metres).
        cdp.wait("[...document.querySelectorAll('#bar .seg .fill')].some(f => parseFloat(f.style.height) > 0)",
                 "an open nozzle on the bar")
        time.sleep(0.5)
        shot = os.path.join(args.out, "monitor.png")
        cdp.screenshot(shot)
        print(f"  screenshot: {shot}")
        if not frames.last():
            raise RuntimeError("the board received no valve frame")

        # The token is what lets a request drive: without it, nothing changes.
        refused = cdp.eval("fetch('/api/command', {method: 'POST', body: 'master all-on'}).then(r => r.status)")
        if refused != 401:
            raise RuntimeError(f"a command without the token got {refused}, expected 401")
        time.sleep(0.2)
        if cdp.eval("document.querySelector('#master .active') && document.querySelector('#master .active').dataset.value") == "all-on":
            raise RuntimeError("a command without the token changed the master switch")
        print("  a command without the token: 401, the master switch unchanged")

        press(cdp, frames, "#master button[data-value='all-on']", lambda m: m == ALL, "master all-on", results)
        press(cdp, frames, "#master button[data-value='off']", lambda m: m == 0, "master off", results)
        press(cdp, frames, "#master button[data-value='auto']", lambda m: m != 0, "master auto", results)
        time.sleep(0.3)
        press(cdp, frames, f"#nozzle-{NOZZLES} button[data-value='force-on']",
              lambda m: m & (1 << (NOZZLES - 1)), f"nozzle {NOZZLES} forced on", results)
        press(cdp, frames, "#nozzle-1 button[data-value='force-off']", lambda m: not m & 1,
              "nozzle 1 forced off", results)
        cdp.wait("document.querySelector('#seg-1').classList.contains('forced')", "the bar to show nozzle 1 forced")
        # The settings: each form sends its command, and the events list shows it applied.
        for form, fields, shown in [
            ("threshold-form", {"threshold": "25"}, "threshold 25 %"),
            ("canopy-form", {"near": "1.0", "far": "1.9"}, "canopy band 1–1.9 m"),
            ("mark-form", {"mark": "browser test"}, 'mark "browser test"'),
        ]:
            sets = "".join(f"document.getElementById({json.dumps(k)}).value = {json.dumps(v)};" for k, v in fields.items())
            cdp.eval(f"(() => {{ {sets} document.getElementById({json.dumps(form)}).requestSubmit(); }})()")
            cdp.wait(f"[...document.querySelectorAll('#events li')].some(li => li.textContent.includes({json.dumps(shown)}))",
                     f"the events to show {shown}", timeout_s=5)
            print(f"  {form}: the events list shows {shown!r}")
        time.sleep(0.4)
        cdp.screenshot(os.path.join(args.out, "monitor-overrides.png"))
        # The first screen of a phone, for the README.
        cdp.call("Emulation.setDeviceMetricsOverride", width=412, height=1400, deviceScaleFactor=1, mobile=True)
        time.sleep(0.3)
        cdp.screenshot(os.path.join(args.out, "monitor-phone.png"), width=412, height=1000)
        cdp.ws.close()

        code = sflm.wait(timeout=60)
        if code != 0:
            raise RuntimeError(f"sflm exited {code}:\n" + "".join(stderr_lines))
        with open(os.path.join(report, "summary.json")) as f:
            summary = json.load(f)
        applied = " | ".join(summary.get("commands", []))
        for c in ("master all-on", "master off", "master auto", f"nozzle {NOZZLES} force-on", "nozzle 1 force-off",
                  "threshold 25 %", "canopy band 1–1.9 m", 'mark "browser test"'):
            if c not in applied:
                raise RuntimeError(f"the report's commands lack {c!r}: {applied}")
        if frames.last()[1] != 0:
            raise RuntimeError(f"the last valve frame is not all-closed: {frames.last()[1]:#05x}")
        worst = max(ms for _, ms in results)
        print(f"monitor in the browser: {len(results)} presses, the slowest reached the valves in {worst:.1f} ms "
              f"(limit {1e3 * LIMIT_S:.0f} ms); {len(frames.frames)} valve frames, {frames.rejected} rejected")
        ok = frames.rejected == 0
        if not ok:
            print(f"error: the board rejected {frames.rejected} candidate frames")
    except Exception as e:  # noqa: BLE001 - any failure is the test's failure, said plainly
        print(f"error: {e}")
    finally:
        stop.set()
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
        shutil.rmtree(work, ignore_errors=True)
    print("1 passed, 0 failed" if ok else "0 passed, 1 failed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
