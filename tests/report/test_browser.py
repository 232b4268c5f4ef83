"""The HTML report in a real headless browser: Debian's Chromium driven by Selenium (through
Debian's chromedriver; nothing is downloaded). The page is opened from disk with every network
request sent to a dead proxy, then checked for rendered plots (SVGs with a size and their
curves' legend text laid out), visible tables with the expected cells, no fetched resources,
and a full-page screenshot that really shows coloured curves.

Needs ``chromium`` and ``chromium-driver`` (Debian packages; ``.ci/run`` installs them) and
``selenium`` (the [test] extra); skipped, saying which is missing, where they are not there.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fake_sweeps import FakeSweep

CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"),
                             "/usr/lib/chromium/chromium") if p and os.path.exists(p)), None)
CHROMEDRIVER = shutil.which("chromedriver") or (
    "/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver") else None)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')")
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("Chromium / chromedriver not found: apt-get install -y chromium "
                    "chromium-driver (Debian packages; .ci/run installs them)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1200,900", "--hide-scrollbars", "--force-device-scale-factor=1",
                # no network: every request would go to a proxy that is not there
                "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture(scope="module")
def page(browser: Any, fake_sweep: FakeSweep) -> Any:  # selenium's WebDriver
    browser.get(fake_sweep.html.resolve().as_uri())
    return browser


def test_plots_render(page: Any) -> None:
    plots = page.execute_script("""
        return Array.from(document.querySelectorAll('figure.plot')).map(f => {
          const s = f.querySelector('svg'), r = s.getBoundingClientRect();
          return {kind: f.dataset.kind, family: f.dataset.family, w: r.width, h: r.height,
                  right: r.right, paths: s.querySelectorAll('path').length,
                  texts: Array.from(s.querySelectorAll('text'))
                    .filter(t => t.getBoundingClientRect().width > 0).map(t => t.textContent)};
        });""")
    assert sorted((p["family"], p["kind"]) for p in plots) == [
        ("ML10", "curve"), ("ML10", "success"), ("ML10", "success"), ("PointReacher", "curve"),
        ("PointReacher", "iqm"), ("SnakeGather", "curve")]
    width = page.execute_script("return document.documentElement.clientWidth")
    for p in plots:
        assert p["w"] > 400 and p["h"] > 150 and p["right"] <= width, p
        assert p["paths"] > 10, p
    curve = next(p for p in plots if p["family"] == "PointReacher" and p["kind"] == "curve")
    for rel in ("none", "random", "her", "advantage", "air"):
        assert f"gh-pointreacher-{rel} (n=5)" in curve["texts"]  # the legend, laid out
    assert "environment steps" in curve["texts"]
    gather = next(p for p in plots if p["family"] == "SnakeGather")
    assert "thesis: 2.72" in gather["texts"]  # Table 2.1's Flat PPO final return, dotted


def test_tables_render(page: Any) -> None:
    shown = page.execute_script("""
        const out = {};
        for (const t of document.querySelectorAll('table')) {
          if (t.closest('details') && !t.closest('details').open) continue;
          const key = t.className + '/' + (t.dataset.family || '');
          out[key] = {h: t.getBoundingClientRect().height,
                      rows: Array.from(t.querySelectorAll('tbody tr')).map(
                        tr => Array.from(tr.cells).map(c => c.innerText.trim()))};
        }
        return out;""")
    for key in ("final/PointReacher", "final/SnakeGather", "final/ML10",
                "thesis-fig34/PointReacher", "thesis-table21/SnakeGather",
                "thesis-table22/SnakeGather", "mw-train/ML10", "mw-test/ML10", "manifest/"):
        assert key in shown and shown[key]["h"] > 40 and shown[key]["rows"], key
    flat_ppo = next(r for r in shown["thesis-table21/SnakeGather"]["rows"] if r[0] == "Flat PPO")
    assert flat_ppo[3:5] == ["3.00", "2.72"]  # initial: ours, thesis
    assert len(shown["thesis-fig34/PointReacher"]["rows"]) == 5


def test_nothing_is_fetched(page: Any) -> None:
    assert page.execute_script("return performance.getEntriesByType('resource').length") == 0
    assert page.title == "taskrl report: fake-sweep"


def test_screenshot_shows_the_page(page: Any, tmp_path: Path) -> None:
    import matplotlib.image

    height = page.execute_script("return document.documentElement.scrollHeight")
    page.set_window_size(1200, min(int(height) + 40, 12000))
    shot = tmp_path / "report.png"
    assert page.save_screenshot(str(shot))
    img = matplotlib.image.imread(str(shot))[..., :3]  # floats in [0, 1]
    assert img.shape[0] > 3000 and img.shape[1] >= 1000
    not_white = (img < 0.9).any(axis=-1).mean()
    assert not_white > 0.02, not_white
    # the curves' first colour (#1f77b4) really is painted, not only in the DOM
    blue = np.abs(img - np.array([0x1F, 0x77, 0xB4]) / 255).max(axis=-1) < 0.06
    assert blue.sum() > 500, blue.sum()
    keep = os.environ.get("TASKRL_REPORT_SCREENSHOT")
    if keep:  # to look at it: TASKRL_REPORT_SCREENSHOT=/tmp/report.png pytest ...
        shutil.copy(shot, keep)
