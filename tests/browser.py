"""Headless Chromium for tests that load a page (Debian's chromium + chromedriver, driven by selenium)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--window-size=1250,900")


@contextlib.contextmanager
def chromium() -> Iterator[object]:
    """Yield a selenium Chrome driver on a fresh profile; skip the test when no browser is installed."""
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        pytest.skip("needs /usr/bin/chromium and /usr/bin/chromedriver (Debian: apt install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="kickflight-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


# BokehJS: the page's named data sources' lengths and a Div's text, in one round trip to the browser (a watcher
# that asked for each apart made four, and on loaded cores missed the 2 s replay phase between its polls)
PAGE_JS = """
const out = {};
try {
  const doc = Bokeh.documents[0];
  for (const name of arguments[0]) { const m = doc.get_model_by_name(name); out[name] = m ? m.data.t.length : -1; }
  const div = doc.get_model_by_name(arguments[1]);
  out[arguments[1]] = div ? div.text : null;
} catch (e) { return null; }
return out;
"""
