"""The documentation: the site builds with warnings as errors, its generated references hold every configuration key
and every subcommand and option, the shipped default configuration is the generated one, and the README keeps the
two set-up commands and links only to files that exist."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pvtol_mav.cli import build_parser
from pvtol_mav.config import ConfigError, load_config
from pvtol_mav.config_reference import SECTIONS, default_toml, keys

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("docs")  # one worker builds the site once for all of them


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("mkdocs_gen_files", reason="the docs extra (part of the test extra)")
    pytest.importorskip("material", reason="the docs extra (part of the test extra)")
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", DISABLE_MKDOCS_2_WARNING="true")
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    log = p.stdout + p.stderr
    assert p.returncode == 0, log
    assert not [ln for ln in log.splitlines() if ln.startswith("WARNING")], log
    return out


def _text(html: Path) -> str:
    return html.read_text()


def test_site_builds_strict_with_every_page(site: Path) -> None:
    for page in ("index", "safety", "troubleshooting", "testing", "architecture", "results", "fidelity",
                 "tutorials/demo", "tutorials/companion", "tutorials/real-sitl", "tutorials/mqtt", "tutorials/docker",
                 "guide/flight", "guide/builtin-sitl", "guide/simulation", "guide/campaign", "guide/tuning",
                 "guide/schedule", "guide/fuzzing", "performance", "reference/configuration",
                 "reference/cli"):  # fmt: skip
        assert (site / page / "index.html").exists() or (site / f"{page}.html").exists(), page
    assert (site / "chapter-71ms.png").exists()
    assert "Propellers off" in _text(site / "tutorials" / "companion" / "index.html")


def test_configuration_reference_has_every_section_and_key(site: Path) -> None:
    html = _text(site / "reference" / "configuration" / "index.html")
    for section in SECTIONS:
        assert f"<code>[{section}]</code>" in html, section
    for k in keys():
        assert f"<code>{k.name}</code>" in html, f"{k.section}.{k.name}"
    assert "m/s²" in html and "[0.004, 0.5]" in html  # a unit and a range


def test_cli_reference_has_every_subcommand_and_option(site: Path) -> None:
    html = _text(site / "reference" / "cli" / "index.html")
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        assert f'id="{name}"' in html, name
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            for opt in action.option_strings:
                assert f"<code>{opt}" in html, f"{name} {opt}"


def test_performance_page_includes_the_benchmarks_report(site: Path) -> None:
    html = _text(site / "performance" / "index.html")
    report = (ROOT / "docs" / "performance" / "measured.md").read_text()
    assert report.startswith("Measured by `python -m benchmarks")
    assert "ratio (goal &lt; 0.5)" in html and "Offboard service latency" in html


def test_example_default_toml_is_the_generated_one_and_loads_as_the_defaults() -> None:
    example = ROOT / "examples" / "default.toml"
    assert example.read_text() == default_toml(), "regenerate: python -m pvtol_mav.config_reference > " + str(example)
    assert load_config(example) == load_config(None)
    assert re.findall(r"^\[(\w+)\]", example.read_text(), re.M) == list(SECTIONS)


def test_documented_ranges_are_the_loaders() -> None:
    """Every range the reference states as bounds is accepted at both ends and refused just outside them."""

    def overrides(section: str, name: str, value: float) -> dict[str, dict[str, object]]:
        if section == "serve" and name.startswith("reconnect_"):  # the two bound each other
            return {section: {"reconnect_min_s": value, "reconnect_max_s": value}}
        return {section: {name: value}}

    checked = 0
    for k in keys():
        if k.bounds is None:
            continue
        integer = isinstance(k.default, int) and not isinstance(k.default, bool)
        for inside, outside in ((k.bounds[0], -1), (k.bounds[1], 1)):
            value = int(inside) if integer else float(inside)
            load_config(None, overrides(k.section, k.name, value))
            beyond = value + outside if integer else value + outside * max(abs(value) * 1e-6, 1e-9)
            with pytest.raises(ConfigError):
                load_config(None, overrides(k.section, k.name, beyond))
        checked += 1
    assert checked >= 35


def test_every_failsafe_is_in_troubleshooting() -> None:
    page = (ROOT / "docs" / "troubleshooting.md").read_text()
    source = "".join(p.read_text() for p in (ROOT / "pvtol_mav" / "offboard").glob("*.py"))
    kinds = set(re.findall(r'(?:trip|Failsafe)\("([a-z_]+)"', source))
    assert {"telemetry_stale", "heartbeat_lost", "geofence", "mode_change"} <= kinds
    for kind in kinds:
        assert f"`{kind}`" in page, kind


def test_readme_is_a_screen_with_the_two_commands_and_working_links() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 40
    assert "pip install '.[sim]' && pvtol-mav demo    # built-in SITL + offboard service" in text
    assert "pip install '.[test]' && pytest           # the tests" in text
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        assert (ROOT / target).exists(), target
    assert "docs/tutorials/companion.md" in text and "docs/safety.md" in text


def test_licence_is_mit() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the pvtol-mav developers" in text
