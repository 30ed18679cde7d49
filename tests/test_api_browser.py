"""The viewer page in headless Chromium: pick a scene, place a transmitter, see the map."""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

from references.api_server import Server

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


@pytest.fixture()
def browser():
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        if os.environ.get("RAYPATH_REQUIRE_BROWSER") == "1":
            pytest.fail("Chromium and chromedriver are required (apt-get install chromium "
                        "chromium-driver)")
        pytest.skip("Chromium not installed")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="raypath-chromium-")
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
                 f"--user-data-dir={profile}", "--window-size=1200,1600"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def test_page_computes_and_shows_a_map(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import Select, WebDriverWait

    srv = Server(tmp_path).start()
    try:
        browser.get(srv.url + "/")
        wait = WebDriverWait(browser, 120)
        wait.until(lambda d: len(Select(d.find_element(By.ID, "shipped")).options) > 0)
        Select(browser.find_element(By.ID, "shipped")).select_by_value("street_canyon")
        browser.find_element(By.ID, "load").click()
        wait.until(ec.text_to_be_present_in_element((By.ID, "status"), "scene ready"))
        # place the transmitter by clicking in the street, west of centre
        canvas = browser.find_element(By.ID, "footprint")
        from selenium.webdriver import ActionChains
        ActionChains(browser).move_to_element_with_offset(canvas, -100, 0).click().perform()
        x = float(browser.find_element(By.ID, "tx-x").get_attribute("value"))
        assert -70 < x < -10
        for field, value in (("tx-z", "8"), ("cell", "5"), ("refl", "1")):
            el = browser.find_element(By.ID, field)
            el.clear()
            el.send_keys(value)
        browser.find_element(By.ID, "submit").click()
        wait.until(ec.text_to_be_present_in_element((By.ID, "status"), ": done"))
        img = browser.find_element(By.ID, "map")
        wait.until(lambda d: d.execute_script(
            "const i = arguments[0]; return i.complete && i.naturalWidth > 100;", img))
        browser.save_screenshot(str(tmp_path / "page.png"))
    finally:
        srv.stop()
