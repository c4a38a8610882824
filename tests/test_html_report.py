"""report.html: one self-contained file whose plots render and whose table sorts in a browser.

The page is built from a stand-in predictor's tables (``draws_predictor.py``), so no fit is
needed. The browser tests open it in headless Chromium (the system's ``chromium``, driven by
Playwright) with every request that is not the file itself refused, so a page that needed the
network would fail; they skip, saying why, where Playwright or Chromium is missing (in CI,
Playwright comes with the ``test`` extra and ``.ci/install-browser`` installs Chromium).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil

import numpy as np
import pandas as pd
import pytest
from draws_predictor import small_world  # tests/ is on sys.path (conftest.py)

from sbi_churn.reports.html import HTML_FILE, write_html_report
from sbi_churn.reports.review import write_levels_to_review

INTERVAL = 0.9


def _tables(world):
    """The Bayesian prediction and retention tables of the stand-in's draws."""
    predictor, features = world
    levels = pd.Index(features["level"], name="level")
    tail = [(1 - INTERVAL) / 2, 1 - (1 - INTERVAL) / 2]
    predictions = pd.DataFrame(index=levels)
    for rate, draws in (("pass_rate", predictor.pass_draws), ("churn_rate", predictor.churn_draws)):
        predictions[rate] = draws.mean(axis=0)
        predictions[f"{rate}_lo"], predictions[f"{rate}_hi"] = np.quantile(draws, tail, axis=0)
    retention_draws = np.cumprod(1 - predictor.churn_draws, axis=1)
    retention = pd.DataFrame({"retention": retention_draws.mean(axis=0)}, index=levels)
    retention["retention_lo"], retention["retention_hi"] = np.quantile(
        retention_draws, tail, axis=0
    )
    return predictions, retention


@pytest.fixture(scope="module")
def page_path(tmp_path_factory):
    folder = tmp_path_factory.mktemp("html")
    world = small_world(n_draws=2000)
    predictor, features = world
    predictions, retention = _tables(world)
    human = pd.DataFrame(
        {
            "level": [1, 2, 3],
            "pass_rate": [0.9, 0.88, 0.91],
            "churn_rate": [0.01, 0.012, 0.009],
            "players": [5000, 4950, 4890],
        }
    )
    point = {"baseline": predictions[["pass_rate", "churn_rate"]] * 0.9}
    review = write_levels_to_review(
        predictor, features, human, [4, 5, 6], folder, point_predictions=point
    )
    write_html_report(
        folder,
        title="Forecast <of> new levels",
        summary=["Fitted on levels <= 3 & forecast the rest."],
        predictions=predictions,
        retention=retention,
        review=review,
        point_predictions=point,
        observed=human,
        observed_retention=(1 - human.set_index("level")["churn_rate"]).cumprod(),
        last_fit_level=3,
        files={"levels to review": "levels_to_review.csv", "not written": "missing.csv"},
    )
    return folder / HTML_FILE


def test_the_page_is_one_file_that_needs_no_network(page_path):
    html = page_path.read_text()
    assert not re.search(r"<script[^>]+src=", html), "a script loaded from elsewhere"
    assert not re.search(r"<link[^>]+href=", html), "a stylesheet loaded from elsewhere"
    assert "Plotly" in html and html.count('class="plotly-graph-div"') == 2


def test_text_is_escaped_and_only_files_that_exist_are_linked(page_path):
    html = page_path.read_text()
    assert "Forecast &lt;of&gt; new levels" in html and "&lt;= 3 &amp; forecast" in html
    assert 'href="levels_to_review.csv"' in html and "missing.csv" not in html
    assert "No diagnostics were run" in html


def _chromium() -> str | None:
    """The system's Chromium, or one named by ``SBI_CHURN_CHROMIUM``."""
    named = os.environ.get("SBI_CHURN_CHROMIUM")
    if named:
        return named
    return next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p),
        None,
    )


browser_needed = pytest.mark.skipif(
    importlib.util.find_spec("playwright") is None or _chromium() is None,
    reason="needs Playwright (the test extra: pip install playwright) and a Chromium browser "
    "(apt-get install chromium, as .ci/install-browser does in CI)",
)


@pytest.fixture(scope="module")
def browser_page(page_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=_chromium(), args=["--no-sandbox", "--disable-gpu"]
        )
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        refused: list[str] = []

        def offline(route):
            if route.request.url.startswith("file:"):
                route.continue_()
            else:
                refused.append(route.request.url)
                route.abort()

        page.route("**/*", offline)
        errors: list[str] = []
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(page_path.as_uri())
        page.wait_for_selector("#retention-plot .main-svg", timeout=20_000)
        yield page, refused, errors
        browser.close()


@browser_needed
def test_the_plots_render_offline_without_script_errors(browser_page):
    page, refused, errors = browser_page
    assert refused == [] and errors == []
    # Levels plot: per rate, band edge + band + mean + baseline + telemetry = 5 traces.
    assert page.locator("#levels-plot .scatterlayer .trace").count() == 10
    # Retention: band edge + band + mean + observed.
    assert page.locator("#retention-plot .scatterlayer .trace").count() == 4
    assert page.locator("#levels-plot path.js-line").count() > 0


def _column(page, header: str) -> list[str]:
    headers = page.locator("#review-table thead th").all_inner_texts()
    at = [h.strip() for h in headers].index(header) + 1
    return page.locator(f"#review-table tbody td:nth-child({at})").all_inner_texts()


@browser_needed
def test_the_review_table_sorts_by_a_clicked_column(browser_page):
    page, _, _ = browser_page
    assert _column(page, "rank") == ["1", "2", "3"]
    level = page.locator("#review-table thead th", has_text=re.compile(r"^level$"))
    level.click()
    assert _column(page, "level") == ["4", "5", "6"]
    assert level.get_attribute("aria-sort") == "ascending"
    level.click()
    assert _column(page, "level") == ["6", "5", "4"]
    page.locator("#review-table thead th", has_text="players lost").click()
    lost = [float(t.split()[0].replace(",", "")) for t in _column(page, "players lost")]
    assert lost == sorted(lost)
