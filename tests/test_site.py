"""The leaderboard site: written beside the Markdown, listed in the manifest, escaped, and working in a
real headless browser (Debian's chromium through its chromedriver, driven by Selenium; skipped with
the reason where they are not installed, a failure under ADPO_BENCH_REQUIRE_BROWSER=1 as in `tox -e site`).
``ADPO_BENCH_UPDATE_SCREENSHOT=1`` also writes docs/site.png, the committed demo leaderboard's index."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from adpo_bench.fileio import append_jsonl, atomic_write_json
from adpo_bench.report.collect import collect
from adpo_bench.report.leaderboard import MANIFEST, write_leaderboard
from adpo_bench.report.site import ASSETS_DIR, PLOTLY_JS, asset_files
from adpo_bench.report.tables import verdicts
from adpo_bench.store.layout import CellDir, ResultStore

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
SUITE = "site"
HOSTILE = '<script>window.hacked=1</script>" onmouseover="window.hacked=2'
SLOPES = {("dppo", "adamw"): 0.02, ("dppo", "adapg"): 0.06, ("idql", "adamw"): 0.02, ("idql", "adapg"): 0.02}
DIVERGED = ("idql", "adapg", 4)  # (algorithm, arm, seed) of the one diverged cell


def _curve(slope: float, seed: int, rows: int = 5) -> list[dict[str, Any]]:
    out = []
    for k in range(rows):
        score = 0.4 + slope * k + 0.01 * ((seed * 7 + k * 3) % 5)
        out.append(
            {
                "iteration": 2 * k,
                "env_steps": 1000 * k,
                "eval_return_mean": 100 * score,
                "normalized_score": score,
                "success_rate": None,
            }
        )
    return out


def _record(algorithm: str, arm: str, seed: int) -> dict[str, Any]:
    """A cell.json like the harness writes, with a config string no page may run as markup."""
    task = {"name": "reach", "score_min": 0.0, "score_max": 100.0, "has_success": False, "note": HOSTILE}
    checkpoint = {"name": "reach-medium-bc", "sha256": f"{seed:064x}"}
    plugin = {"distribution": "adpo-bench", "version": "0.1.0", "entry_point": "adpo_bench.x:Y"}
    return {
        "cell": {
            "algorithm": algorithm,
            "arm": arm,
            "seed": seed,
            "suite": SUITE,
            "task": "reach",
            "config": {"task": task, "checkpoint": checkpoint, "seed": seed, "algorithm": {"name": algorithm}},
            "execution": {"device": "cpu", "workers": 2, "env_workers": 0},
        },
        "provenance": {
            "git_commit": "0123abc-dirty" if seed == 3 else "0123abc",  # seed 3's checkouts had changes
            "python": "3.11.7",
            "host": {"name": "testhost", "machine": "x86_64", "cpus": 2},
            "packages": {"torch": "2.13.0"},
            "plugins": {
                "algorithm": {"name": algorithm, **plugin},
                "optimizers": [{"name": arm, **plugin}],
            },
        },
    }


def _write_cell(store: ResultStore, algorithm: str, arm: str, seed: int) -> dict[str, Any]:
    relpath = f"reach/{algorithm}/{arm}/seed{seed}-{seed:012d}"
    cell = CellDir(store.suite_dir(SUITE) / relpath)
    cell.path.mkdir(parents=True)
    cell.write_cell(_record(algorithm, arm, seed))
    diverged = (algorithm, arm, seed) == DIVERGED
    append_jsonl(cell.curve_jsonl, _curve(SLOPES[(algorithm, arm)], seed, rows=4 if diverged else 5))
    if diverged:
        atomic_write_json(cell.diverged_json, {"iteration": 7, "quantity": "loss", "unevaluated": [[8, 4000]]})
    atomic_write_json(cell.summary_json, {"iterations": 8, "torch_threads": 3, "wall_time_s": 1.0})
    return {
        "cell_id": f"{seed:016d}",
        "relpath": relpath,
        "algorithm": algorithm,
        "arm": arm,
        "task": "reach",
        "seed": seed,
    }


@pytest.fixture
def store(tmp_path: Path) -> ResultStore:
    store = ResultStore(tmp_path / "results")
    records = [_write_cell(store, a, arm, seed) for (a, arm) in SLOPES for seed in range(5)]
    plan = {
        "suite": SUITE,
        "baseline": "adamw",
        "arms": ["adamw", "adapg"],
        "tasks": ["reach"],
        "algorithms": ["dppo", "idql"],
        "metrics": {"reach": "normalized_score"},
        "sweep": None,
        "cells": records,
    }
    store.write_plan(SUITE, plan)
    return store


def _pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


def _references(page: Path) -> list[str]:
    return re.findall(r'(?:src|href)="([^"]*)"', page.read_text())


def test_the_site_is_written_listed_and_links_only_to_its_own_files(store: ResultStore, tmp_path: Path):
    folder = write_leaderboard(store, SUITE, tmp_path / "boards")
    site = folder / "site"
    names = {str(p.relative_to(site)) for p in _pages(site)}
    assert {"index.html", "rankings.html", "cells.html", "curves-reach.html"} <= names
    assert {f"cells/reach/{a}/{arm}/seed{s}.html" for (a, arm) in SLOPES for s in range(5)} <= names
    listed = json.loads((folder / MANIFEST).read_text())["files"]
    assert {f"site/{n}" for n in names} <= set(listed)
    assets = tmp_path / "boards" / ASSETS_DIR
    assert (assets / PLOTLY_JS).read_bytes() == asset_files()[PLOTLY_JS]
    assert json.loads((assets / MANIFEST).read_text())["files"] == sorted(asset_files())
    for page in _pages(site):
        for ref in _references(page):
            if ref.startswith("data:") or ref.startswith("#"):
                continue
            assert "://" not in ref, (page, ref)  # nothing from the network
            assert (page.parent / ref.split("#")[0]).is_file(), (page, ref)


def test_store_strings_are_escaped(store: ResultStore, tmp_path: Path):
    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    page = (site / "cells/reach/dppo/adamw/seed0.html").read_text()
    assert r"&lt;script&gt;window.hacked=1&lt;/script&gt;\&quot; onmouseover=\&quot;" in page
    for path in _pages(site):
        assert "<script>window.hacked" not in path.read_text(), path
        assert '" onmouseover="' not in path.read_text(), path


def test_a_cell_page_shows_its_provenance(store: ResultStore, tmp_path: Path):
    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    page = (site / "cells/reach/dppo/adapg/seed3.html").read_text()
    for shown in (f"{3:064x}", "<th>torch threads</th><td>3</td>", "adpo_bench.x:Y", "testhost x86_64", "0123abc"):
        assert shown in page
    assert "<th>checkout</th><td>with uncommitted changes" in page
    assert "wall_time_s&quot;" not in page  # timings, which depend on the machine, stay in timings.csv
    assert "<th>checkout</th><td>clean</td>" in (site / "cells/reach/dppo/adapg/seed2.html").read_text()
    assert "4 of 20 cells ran from a checkout with uncommitted changes" in (site / "index.html").read_text()
    diverged = (site / "cells/reach/idql/adapg/seed4.html").read_text()
    assert "diverged at iteration 7" in diverged and '"kind":"floor"' in diverged


def test_regeneration_changes_no_byte_of_site_or_assets(store: ResultStore, tmp_path: Path):
    write_leaderboard(store, SUITE, tmp_path / "a")
    write_leaderboard(store, SUITE, tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert any(f.parts[0] == ASSETS_DIR for f in files) and any("site" in f.parts for f in files)
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_a_cell_that_leaves_the_plan_loses_its_page_and_nothing_else_goes(store: ResultStore, tmp_path: Path):
    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    (site / "notes.html").write_text("mine")
    plan = store.read_plan(SUITE)
    assert plan is not None
    kept = [c for c in plan["cells"] if not (c["algorithm"] == "dppo" and c["arm"] == "adamw" and c["seed"] == 0)]
    atomic_write_json(store.plan_json(SUITE), {**plan, "cells": kept})
    write_leaderboard(store, SUITE, tmp_path)
    assert not (site / "cells/reach/dppo/adamw/seed0.html").exists()
    assert (site / "cells/reach/dppo/adamw/seed1.html").exists()
    assert (site / "notes.html").read_text() == "mine"


# --- in a real browser ----------------------------------------------------------------------------------


def _browser_missing() -> str | None:
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'adpo-bench[test]')"
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        return f"no headless browser: {', '.join(missing)} missing (apt-get install chromium chromium-driver)"
    return None


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    reason = _browser_missing()
    if reason is not None:
        if os.environ.get("ADPO_BENCH_REQUIRE_BROWSER"):
            pytest.fail(reason)
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    os.environ["SE_OFFLINE"] = "true"  # Selenium Manager, should it be asked at all, fetches nothing
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(argument)
    options.add_argument("--window-size=1280,800")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def _open(driver: Any, page: Path) -> list[dict[str, Any]]:
    """Load the page; the browser's console messages of level SEVERE (errors) it logged."""
    driver.get(page.resolve().as_uri())
    return [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]


def _drawn(driver: Any) -> list[str]:
    return driver.execute_script("return [...document.querySelectorAll('.js-plotly-plot')].map(e => e.id)")


def test_every_page_loads_without_console_errors_and_draws_its_figures(browser: Any, store: ResultStore, tmp_path):
    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    for page in _pages(site):
        assert _open(browser, page) == [], page
        figures = re.findall(r'<div id="([^"]+)" class="figure">', page.read_text())
        assert _drawn(browser) == figures, page
    assert "hacked" not in browser.execute_script("return Object.keys(window).join(' ')")


def _labels(driver: Any) -> list[tuple[str, str, str]]:
    return driver.execute_script(
        "return [...document.querySelectorAll('table.verdicts td')].map("
        "td => [td.closest('table').dataset.arm, td.dataset.label, td.title])"
    )


def test_the_verdict_table_shows_the_stores_verdicts(browser: Any, store: ResultStore, tmp_path: Path):
    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    assert _open(browser, site / "index.html") == []
    expected = [
        (c.arm, c.verdict.label, f"{c.verdict.statistic_text()}, n={c.verdict.n_candidate}v{c.verdict.n_baseline}")
        for c in verdicts(collect(store, SUITE))
        if c.verdict is not None
    ]
    assert [label for _, label, _ in expected] == ["above", "on par"]  # dppo's adapg rises faster, idql's does not
    assert [tuple(x) for x in _labels(browser)] == expected


def test_a_curve_has_each_seed_as_a_trace_shown_from_the_legend(browser: Any, store: ResultStore, tmp_path: Path):
    from selenium.webdriver.common.by import By

    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    assert _open(browser, site / "curves-reach.html") == []
    seeds = "return document.getElementById('curve-dppo').data.filter(t => t.meta.kind === 'seed')"
    traces = browser.execute_script(seeds + ".map(t => [t.meta.arm, t.meta.seed, t.visible, t.y.length])")
    assert [tuple(t) for t in traces] == [(arm, s, "legendonly", 5) for arm in ("adamw", "adapg") for s in range(5)]
    items = browser.find_elements(By.CSS_SELECTOR, "#curve-dppo g.traces")
    [item] = [i for i in items if i.text == "adapg seed 2"]
    toggle = item.find_element(By.CSS_SELECTOR, "rect.legendtoggle")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", toggle)
    toggle.click()
    deadline = time.monotonic() + 5  # Plotly waits out a double click before it toggles
    while time.monotonic() < deadline:
        shown = browser.execute_script(seeds + ".filter(t => t.visible === true).map(t => [t.meta.arm, t.meta.seed])")
        if shown:
            break
        time.sleep(0.1)
    assert [tuple(s) for s in shown] == [("adapg", 2)]


def test_a_cell_page_shows_its_config(browser: Any, store: ResultStore, tmp_path: Path):
    from selenium.webdriver.common.by import By

    site = write_leaderboard(store, SUITE, tmp_path) / "site"
    assert _open(browser, site / "cells/reach/idql/adamw/seed1.html") == []
    shown = json.loads(browser.find_element(By.ID, "config").text)
    assert shown == _record("idql", "adamw", 1)["cell"]
    assert shown["config"]["task"]["note"] == HOSTILE
    assert _drawn(browser) == ["cell-curve"]
    assert browser.execute_script("return window.hacked") is None


def _committed_labels(suite: str) -> list[tuple[str, str]]:
    with open(ROOT / "leaderboards" / suite / "verdicts.csv", newline="") as fh:
        return [(row["arm"], row["label"]) for row in csv.DictReader(fh)]


def test_the_committed_leaderboards_sites_load_and_show_their_verdicts(browser: Any, tmp_path: Path):
    suites = sorted(p.parent.parent.name for p in (ROOT / "leaderboards").glob("*/site/index.html"))
    assert "demo" in suites
    for suite in suites:
        assert _open(browser, ROOT / "leaderboards" / suite / "site" / "index.html") == [], suite
        labels = [(arm, label) for arm, label, _ in _labels(browser)]
        assert labels == _committed_labels(suite), suite
    _open(browser, ROOT / "leaderboards" / "demo" / "site" / "index.html")
    shot = tmp_path / "site.png"
    browser.save_screenshot(str(shot))
    assert shot.read_bytes().startswith(b"\x89PNG")
    if os.environ.get("ADPO_BENCH_UPDATE_SCREENSHOT"):
        shutil.copyfile(shot, ROOT / "docs" / "site.png")
