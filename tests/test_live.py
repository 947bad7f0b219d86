"""The live view in a real browser: `knee-ctl run --live` with real processes, headless
Chromium driven by Selenium with real mouse events."""

import json
import math
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import msgspec
import numpy as np
import pytest

pytestmark = pytest.mark.realtime

INSTALL = "install it with `apt-get install -y chromium chromium-driver` (Debian) and `pip install selenium` (the dev extras)"


def _browser():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (chromium and driver):
        pytest.skip(f"headless Chromium or chromedriver not found: {INSTALL}")
    try:
        from selenium import webdriver
    except ImportError:
        pytest.skip(f"selenium is not installed: {INSTALL}")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1280,900"):
        opts.add_argument(a)
    return webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=driver))


class _Run:
    """`knee-ctl run --live` until Ctrl-C, its stderr read in a thread."""

    def __init__(self, out):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "knee_ctl.cli.main", "run", "--live", "--port", "0", "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line)
            self.lines.put(line)

    def url(self, timeout_s=30.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                assert self.proc.poll() is None, "knee-ctl run --live ended early:\n" + "".join(self.err)
                continue
            m = re.search(r"http://127\.0\.0\.1:\d+/\?token=[\w-]+", line)
            if m:
                return m.group(0)
        raise AssertionError("no live-view URL printed:\n" + "".join(self.err))

    def interrupt(self, timeout_s=40.0) -> tuple[int, str]:
        self.proc.send_signal(signal.SIGINT)  # Ctrl-C: how a live run ends
        out, _ = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out

    def kill(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _post(base, path, body, token=None):
    headers = {"Content-Type": "application/json"}
    if token is not None:
        headers["X-Knee-Token"] = token
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(), headers=headers, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


@pytest.mark.slow  # a real run driven in headless Chromium
def test_drag_the_cutter_and_draw_a_constraint_in_a_browser(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    drv = _browser()
    out = tmp_path / "run"
    run = _Run(out)
    try:
        url = run.url()
        base, token = url.split("/?token=")
        drv.get(url)
        wait = WebDriverWait(drv, 15, poll_frequency=0.05)
        canvas = drv.find_element(By.ID, "view")
        wait.until(lambda d: d.find_element(By.ID, "safe").text == "armed")

        # At least 30 frames a second reach the page (the server sends 50).
        def fps(d):
            try:
                return float(d.find_element(By.ID, "t-fps").text.split()[0])
            except (ValueError, IndexError):
                return 0.0

        wait.until(lambda d: fps(d) >= 30)
        px_per_m = float(canvas.get_attribute("data-px-per-m"))
        w, h = canvas.size["width"], canvas.size["height"]

        def cutter_px():
            return [float(v) for v in canvas.get_attribute("data-cutter-px").split(",")]

        def shown_mm():
            pos = drv.find_element(By.ID, "pos")
            return float(pos.get_attribute("data-x-mm")), float(pos.get_attribute("data-y-mm"))

        def at(px, py):  # Selenium's offsets are from the element's centre
            return px - w / 2, py - h / 2

        x0 = shown_mm()
        c0 = cutter_px()

        # An invalid curve (a sliver no zone II fits in) is refused, with the reason shown.
        drv.find_element(By.ID, "draw").click()
        for dx, dy in ((-10, 0), (0, -1), (10, 0), (0, 1)):
            ActionChains(drv).move_to_element_with_offset(canvas, *at(c0[0] + dx * 1e-3 * px_per_m, c0[1] + dy * 1e-3 * px_per_m)).click().perform()
        drv.find_element(By.ID, "apply").click()
        wait.until(lambda d: "refused" in d.find_element(By.ID, "message").text)
        assert "zone II" in drv.find_element(By.ID, "message").text
        drv.find_element(By.ID, "cancel").click()

        # A smaller hexagon about the cutter, clicked point by point, is swapped in.
        drv.find_element(By.ID, "draw").click()
        for k in range(6):
            a = 2 * math.pi * k / 6
            ActionChains(drv).move_to_element_with_offset(canvas, *at(c0[0] + 16e-3 * px_per_m * math.cos(a), c0[1] - 16e-3 * px_per_m * math.sin(a))).click().perform()
        drv.find_element(By.ID, "apply").click()
        wait.until(lambda d: "new constraint in force" in d.find_element(By.ID, "message").text)

        # Drag the cutter with the mouse across the boundary (+x): the spring hand pulls it.
        ActionChains(drv).move_to_element_with_offset(canvas, *at(*c0)).click_and_hold().perform()
        steps, reach_m = 12, 22e-3
        for i in range(1, steps + 1):
            ActionChains(drv).move_to_element_with_offset(canvas, *at(c0[0] + reach_m * px_per_m * i / steps, c0[1])).perform()
            time.sleep(0.08)
        wait.until(lambda d: d.find_element(By.ID, "zone").get_attribute("data-zone") in ("2", "3"))
        time.sleep(1.0)  # let it settle on the boundary
        assert drv.find_element(By.ID, "zone").text in ("II", "III")
        x1 = shown_mm()
        assert x1[0] - x0[0] > 8.0, f"the page shows the cutter at {x1} mm, from {x0} mm: it should have followed the mouse"
        assert drv.find_element(By.ID, "hand").text == "mouse hand on the handle"
        shot = tmp_path / "live_view.png"
        drv.save_screenshot(str(shot))
        if os.environ.get("KNEE_SCREENSHOT_DIR"):
            os.makedirs(os.environ["KNEE_SCREENSHOT_DIR"], exist_ok=True)
            shutil.copy(shot, os.path.join(os.environ["KNEE_SCREENSHOT_DIR"], "live_view.png"))
        ActionChains(drv).release().perform()
        wait.until(lambda d: d.find_element(By.ID, "hand").text == "hand off the handle")

        # Without the token, nothing that moves the robot is accepted.
        assert _post(base, "/api/hand", {"x_m": 0.15, "y_m": 0.157, "on_handle": True})[0] == 403
        assert _post(base, "/api/constraint", {"points_m": [[0.12, 0.15], [0.14, 0.15], [0.14, 0.16], [0.12, 0.16]]}, token="wrong")[0] == 403
        code, reply = _post(base, "/api/hand", {"x_m": float("nan"), "y_m": 0.157, "on_handle": True}, token=token)
        assert code == 400 and "x_m" in reply["error"]
    finally:
        drv.quit()
        if run.proc.poll() is None:
            code, _ = run.interrupt()
        else:
            code, _ = run.proc.returncode, run.proc.stdout.read()
        run.kill()
    assert code == 0, "".join(run.err)[-3000:]
    # The run's own record: the robot moved toward the mouse, stayed out of zone III beyond
    # the thesis's penetration, and the drawn constraint is kept.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hand_samples"]["accepted"] > 5 and summary["hand_samples"]["rejected"] == 0
    with np.load(out / "telemetry.npz") as d:
        cols = list(d["columns"])
        q = d["data"][:, [cols.index("q0"), cols.index("q1")]]
    l1, l2 = 0.13, 0.157
    x = l1 * np.cos(q[:, 0]) + l2 * np.cos(q.sum(axis=1))
    assert np.max(x) - x[0] > 8e-3, "the telemetry should show the cutter moved over 8 mm in +x"
    drawn = json.loads((out / "live_constraints.json").read_text())
    assert len(drawn) == 1 and len(drawn[0]["points_m"]) == 6
    assert summary["live_constraints"] == 1
    assert summary["max_penetration_mm"] < 1.0, "measured against the constraint in force at each tick"


def test_a_drawn_constraint_is_checked_before_the_host_may_use_it(default_resolved):
    from functools import partial

    from knee_ctl.config.scenario import build_arm, build_constraint
    from knee_ctl.control import drawn
    from knee_ctl.control.drawn import DrawError, parse_points

    current, arm = build_constraint(default_resolved), build_arm(default_resolved)
    region = msgspec.to_builtins(default_resolved.target.monitor.region)
    build_drawn = partial(drawn.build_drawn, margin_m=drawn.monitor_margin_m(default_resolved, current))
    cx, cy = region["centre_m"]
    hexagon = [[cx + 0.016 * math.cos(a), cy + 0.016 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 6, endpoint=False)]
    v = build_drawn(parse_points(hexagon), current, region, arm, (cx, cy, 0.0))
    assert v.query(cx, cy, 0.0).zone == 1
    with pytest.raises(DrawError, match="zone III"):
        build_drawn(parse_points(hexagon), current, region, arm, (cx + 0.015, cy, 0.0))
    with pytest.raises(DrawError, match="monitor"):
        build_drawn(parse_points([[x * 2 - cx, y * 2 - cy] for x, y in hexagon]), current, region, arm, (cx, cy, 0.0))
    with pytest.raises(DrawError, match="at least 4"):
        parse_points(hexagon[:3])
    with pytest.raises(DrawError, match="finite"):
        parse_points([[math.nan, 0.0], *hexagon])
    bowtie = [[cx - 0.01, cy - 0.01], [cx + 0.01, cy + 0.01], [cx + 0.01, cy - 0.01], [cx - 0.01, cy + 0.01]]
    with pytest.raises(DrawError):
        build_drawn(parse_points(bowtie), current, region, arm, (cx, cy, 0.0))
