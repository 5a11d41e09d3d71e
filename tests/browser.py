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


# BokehJS: the page's document and its named data sources
SOURCE_LENGTH_JS = """
try { return Bokeh.documents[0].get_model_by_name(arguments[0]).data.t.length; } catch (e) { return -1; }
"""
TEXT_JS = "try { return Bokeh.documents[0].get_model_by_name(arguments[0]).text; } catch (e) { return null; }"
