"""The flight page in a real headless browser (Debian's chromium through selenium): pages written
by `quad sitl`, `quad simulate` and `quad view` load from file:// without an error, fetch
nothing, draw the traces their logs hold, and answer the mouse."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from sim.flightlog import read_log
from sim.vehicle import bundled_vehicle
from tools.cli import main

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")


@pytest.fixture(scope="module")
def browser():
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: the browser test needs Debian's chromium and "
                    "chromium-driver (make test installs them)")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--window-size=1280,1000"):
        options.add_argument(argument)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    yield driver
    driver.quit()


def quad(*argv: str) -> int:
    with contextlib.redirect_stdout(io.StringIO()):
        return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    """A short SITL flight's page, a simulated flight's page, and both overlaid by quad view."""
    folder = tmp_path_factory.mktemp("pages")
    sitl = folder / "sitl"
    assert quad("sitl", "--scenario", "square_z", "--lockstep", "--no-plots", "--duration", "1",
                "--out", sitl) in (0, 1)                         # 1 s of square_z: not completed
    assert quad("simulate", "--vehicle", bundled_vehicle("thesis"), "--trajectory", "liftoff",
                "--period", "0.05", "--out", folder / "liftoff.csv") == 0
    [runtime_log] = sorted((sitl / "logs").glob("flight-*[0-9].csv"))
    assert quad("view", runtime_log, folder / "liftoff.csv", "--out", folder / "both.html") == 0
    assert quad("view", runtime_log, "--max-points", "50", "--out", folder / "coarse.html") == 0
    return {"sitl": sitl / "flight.html", "simulate": folder / "liftoff.html", "both": folder / "both.html",
            "coarse": folder / "coarse.html", "runtime_log": runtime_log}


def load(browser, page: Path) -> None:
    browser.get_log("browser")                                   # forget what earlier pages said
    browser.get(page.as_uri())
    WebDriverWait(browser, 15).until(lambda d: d.execute_script(
        "return document.documentElement.dataset.ready || document.documentElement.dataset.errors"))


def count(browser, selector: str) -> int:
    return browser.execute_script("return document.querySelectorAll(arguments[0]).length", selector)


def attributes(browser, selector: str, name: str) -> list[str]:
    return browser.execute_script(
        "return [...document.querySelectorAll(arguments[0])].map((e) => e.getAttribute(arguments[1]))",
        selector, name)


@pytest.mark.parametrize("name", ["sitl", "simulate", "both"])
def test_each_page_loads_without_an_error_and_fetches_nothing(browser, pages, name):
    load(browser, pages[name])
    severe = [entry for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]
    assert severe == []
    assert browser.execute_script("return window.viewErrors") == []
    assert browser.execute_script("return document.documentElement.dataset.ready") == "true"
    assert browser.execute_script("return performance.getEntriesByType('resource').length") == 0


def test_the_sitl_page_draws_the_path_its_waypoints_the_modes_and_the_estimate(browser, pages):
    log = read_log(pages["runtime_log"])
    name = pages["runtime_log"].stem
    load(browser, pages["sitl"])
    assert attributes(browser, "path.path3d", "data-log") == [name]
    [path] = attributes(browser, "path.path3d", "d")
    assert path.count("L") == len(log) - 1                       # every row, no downsampling here
    target = log.stack(("target_x", "target_y", "target_z"))
    distinct = 1 + int((np.diff(target, axis=0) != 0).any(axis=1).sum())
    assert count(browser, "circle.waypoint") == distinct
    names = log.sidecar["modes"]
    logged = {names[int(code)] for code in np.unique(log["mode"])}
    assert set(attributes(browser, "rect.mode-lane", "data-mode")) == logged
    assert {"DISARMED", "ARMED", "FLYING"} <= logged
    line_panels = count(browser, ".group .panel")
    runs = 1 + int((np.diff(log["mode"]) != 0).sum())
    assert count(browser, "rect.mode-band") == runs * line_panels
    for panel in ("x", "y", "z", "roll", "pitch", "yaw", "m1", "m4"):
        assert attributes(browser, f'path.series[data-panel="{panel}"]', "data-log") != [], panel
    for panel in ("est_u", "est_v", "est_w", "est_p", "est_q", "est_r"):
        assert attributes(browser, f'path.series[data-panel="{panel}"]', "data-label") == ["true", "estimate"]
    assert all(d.count("L") > 10 for d in attributes(browser, "path.series", "d"))


def test_the_overlay_draws_each_log_in_each_panel_and_a_click_on_its_name_hides_it(browser, pages):
    load(browser, pages["both"])
    names = [pages["runtime_log"].stem, "liftoff"]
    assert attributes(browser, "path.path3d", "data-log") == names
    assert attributes(browser, 'path.series[data-panel="z"][data-label="measured"]', "data-log") == names
    assert attributes(browser, 'path.series[data-panel="m2"]', "data-log") == names
    assert attributes(browser, 'path.series[data-panel="est_u"]', "data-log") == [names[0]] * 2  # SITL only
    shown = count(browser, 'path.series[data-log="liftoff"]')
    assert shown == 3 + 3 + 3 + 4                               # x y z with targets, attitude, motors
    browser.find_element(By.CSS_SELECTOR, 'tr[data-log="liftoff"] .log-name').click()
    assert attributes(browser, "path.path3d", "data-log") == names[:1]
    assert count(browser, 'path.series[data-log="liftoff"]') == 0
    browser.find_element(By.CSS_SELECTOR, 'tr[data-log="liftoff"] .log-name').click()
    assert count(browser, 'path.series[data-log="liftoff"]') == shown


def test_a_drag_across_a_panel_zooms_every_panel_and_the_cursor_reads_each_log_out(browser, pages):
    load(browser, pages["both"])
    panel = browser.find_element(By.CSS_SELECTOR, 'svg.time-panel[data-panel="x"]')
    before = attributes(browser, 'path.series[data-panel="z"]', "d")
    ActionChains(browser).move_to_element_with_offset(panel, -200, 0).click_and_hold() \
        .move_by_offset(150, 0).release().perform()
    zoomed = browser.execute_script("return document.documentElement.dataset.range")
    start, end = (float(v) for v in zoomed.split(","))
    assert 0 < start < end
    assert attributes(browser, 'path.series[data-panel="z"]', "d") != before
    ActionChains(browser).double_click(panel).perform()
    assert browser.execute_script("return document.documentElement.dataset.range") == "full"
    assert attributes(browser, 'path.series[data-panel="z"]', "d") == before
    left = -panel.size["width"] / 2 + 62 + 20                    # just after t = 0: both logs flew then
    ActionChains(browser).move_to_element_with_offset(panel, int(left), 0).perform()
    readout = browser.find_element(By.CSS_SELECTOR, '.panel[data-panel="x"] .readout').text.splitlines()
    assert readout[0].startswith("t = ") and len(readout) == 1 + 4   # each log measured and its target
    assert all(not line.endswith("–") for line in readout)
    assert [line.split(":")[0] for line in readout[1:]] == [
        f"{pages['runtime_log'].stem} measured", f"{pages['runtime_log'].stem} target", "liftoff measured",
        "liftoff target"]
    assert count(browser, "circle.marker3d") == 2                # where each vehicle is at that time


def test_a_drag_turns_the_3d_view_and_a_double_click_turns_it_back(browser, pages):
    load(browser, pages["sitl"])
    view = browser.find_element(By.ID, "view3d")
    before = attributes(browser, "path.path3d", "d")
    ActionChains(browser).click_and_hold(view).move_by_offset(80, 30).release().perform()
    assert attributes(browser, "path.path3d", "d") != before
    ActionChains(browser).double_click(view).perform()
    assert attributes(browser, "path.path3d", "d") == before


def test_a_downsampled_page_says_so_and_draws_no_more_than_its_points(browser, pages):
    load(browser, pages["coarse"])
    note = browser.find_element(By.CSS_SELECTOR, "p.downsampled").text
    assert "at most 50 points" in note
    assert all(d.count("M") + d.count("L") <= 50 for d in attributes(browser, "path.series", "d"))
    assert all(d.count("L") >= 20 for d in attributes(browser, "path.path3d", "d"))
