"""The tablet pages in a real browser: headless Chromium at 1280x800 (Selenium and
Debian's chromium-driver) taps answers, submits, and the answers are in the
database; a submission the server refuses shows its message on the page.
Screenshots are kept under the test's tmp dir, or $PEPPER_TEST_ARTIFACTS if set."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pepper_app.study.db import StudyDB
from pepper_app.study.design import Study, load_study
from pepper_app.study.scaffold import write_study
from pepper_app.study.tablet_server import TabletServer

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
)

CHROME_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-sync",
    "--disable-component-update",
    "--window-size=1280,800",
)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = os.environ.get("PEPPER_TEST_ARTIFACTS")
    path = Path(env) / "browser" if env else tmp_path_factory.mktemp("screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="pepper-chromium-")
    options = Options()
    options.binary_location = CHROMIUM  # type: ignore[assignment]
    for flag in (*CHROME_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(DRIVER), options=options)
    # The tablet's viewport exactly (a window of 1280x800 leaves less for the page).
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": False},
    )
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[TabletServer, StudyDB, Study]]:
    study = load_study(write_study(tmp_path / "s", participants=2, seed=0).root)
    with StudyDB(study.db_path) as db:
        db.enrol("P01", study.condition_of("P01").name)
        with TabletServer(db, study.questionnaires) as srv:
            yield srv, db, study


def _wait_for(driver: Any, predicate: Any, timeout: float = 10.0) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout).until(lambda d: predicate(d))


def _error_text(driver: Any) -> str:
    return str(driver.find_element("id", "error").text)


def test_sam_page_taps_submit_and_stores(served: tuple, browser: Any, artifacts: Path) -> None:
    srv, db, _ = served
    _, url = srv.issue("P01", 1, "sam")
    browser.get(url)
    assert browser.execute_script("return [window.innerWidth, window.innerHeight]") == [1280, 800]
    browser.save_screenshot(str(artifacts / "sam.png"))
    browser.find_element("id", "sam_valence-8").click()
    browser.find_element("id", "sam_arousal-3").click()
    assert "selected" in browser.find_element("id", "sam_valence-8").get_attribute("class")
    browser.save_screenshot(str(artifacts / "sam-answered.png"))
    browser.find_element("id", "submit").click()
    _wait_for(browser, lambda d: d.current_url.endswith("/thanks"))
    browser.save_screenshot(str(artifacts / "thanks.png"))
    assert {(a.item, a.value) for a in db.answers()} == {("sam_valence", 8), ("sam_arousal", 3)}


@pytest.mark.parametrize("qid", ["nars", "ues_sf"])
def test_likert_pages_fit_the_tablet_and_store_every_item(
    served: tuple, browser: Any, artifacts: Path, qid: str
) -> None:
    srv, db, study = served
    q = study.questionnaires[qid]
    _, url = srv.issue("P01", 1, qid)
    browser.get(url)
    width = browser.execute_script("return document.documentElement.scrollWidth")
    assert width <= 1280  # no sideways scrolling on the tablet
    browser.save_screenshot(str(artifacts / f"{qid}.png"))
    # Submitting with nothing answered is refused on the page.
    browser.find_element("id", "submit").click()
    assert "Please answer every question" in _error_text(browser)
    chosen = {}
    for n, item in enumerate(q.item_ids):
        value = n % 5 + 1
        button = browser.find_element("id", f"{item}-{value}")
        browser.execute_script("arguments[0].scrollIntoView(true);", button)
        height = button.size["height"]
        assert height >= 60  # large touch targets
        button.click()
        chosen[item] = value
    browser.find_element("id", "submit").click()
    _wait_for(browser, lambda d: d.current_url.endswith("/thanks"))
    stored = {a.item: a.value for a in db.answers() if a.questionnaire == qid}
    assert stored == chosen


def test_server_refusals_are_shown_on_the_page(
    served: tuple, browser: Any, artifacts: Path
) -> None:
    srv, db, _ = served
    token, url = srv.issue("P01", 1, "sam")
    browser.get(url)
    browser.find_element("id", "sam_valence-5").click()
    browser.find_element("id", "sam_arousal-5").click()
    # An out-of-range value slipped past the page: the server's 400 message shows.
    browser.execute_script("window.pepperPage.answers.sam_valence = 12;")
    browser.find_element("id", "submit").click()
    _wait_for(browser, lambda d: "outside 1..9" in _error_text(d))
    browser.save_screenshot(str(artifacts / "sam-error.png"))
    assert db.answers() == []
    # Another device answered with this token first: the page shows the 403.
    db.redeem(token, {"sam_valence": 2, "sam_arousal": 2}, '{"other":1}')
    browser.find_element("id", "sam_valence-6").click()
    browser.find_element("id", "submit").click()
    _wait_for(browser, lambda d: "already answered" in _error_text(d))
    assert {a.value for a in db.answers()} == {2}
