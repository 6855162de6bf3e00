import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))

DATA = TESTS.parents[0].parent / "shared" / "data"


@pytest.fixture
def data_dir() -> Path:
    """The shared real-data folder beside the checkout; skips when it is absent."""
    if not DATA.is_dir():
        pytest.skip(f"real data not found at {DATA} (it lives in ../shared/data beside the repo)")
    return DATA


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    # No test may touch the user's real cache folder.
    monkeypatch.setenv("ANIMSYNTH_CACHE", str(tmp_path / "user-cache"))


def pytest_terminal_summary(terminalreporter):
    """The hostile suites' counts, at the end of the output (CI's log shows them)."""
    hostile = sys.modules.get("hostile")
    for line in getattr(hostile, "SUMMARY_LINES", []):
        terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def studio_template(tmp_path_factory):
    """One run of the studio over monster.json that the studio tests fork from (see
    tests/studiotools.py); no test edits it."""
    from studiotools import monster_model

    from animsynth.runtime.cli import load_plugins

    load_plugins()
    return monster_model(tmp_path_factory.mktemp("studio-template"))


@pytest.fixture
def studio(studio_template, tmp_path):
    """A studio model of this test's own over a fresh copy of monster.json in ``tmp_path``,
    its caches forked from the template run (it starts in milliseconds, not seconds)."""
    from studiotools import monster_model

    before = studio_template.graph.to_json()
    yield monster_model(tmp_path, studio_template)
    assert studio_template.graph.to_json() == before, "a test edited the template"
