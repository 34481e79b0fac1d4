"""Docs stay true: commands they show exist and answer --help, links and images resolve."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from hand_rig.cli import COMMANDS

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
COMMAND = re.compile(r"python -m hand_rig ([a-z][a-z0-9-]*)")


def _targets(page):
    text = page.read_text(encoding="utf-8")
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+://", target) or target.startswith("#"):
            continue
        yield target.split("#", 1)[0]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_links_and_images_resolve(page):
    missing = [t for t in _targets(page) if t and not (page.parent / t).exists()]
    assert not missing, f"{page.name} links to missing files: {missing}"


def test_every_documented_command_exists_and_has_help():
    shown = set()
    for page in PAGES:
        shown |= set(COMMAND.findall(page.read_text(encoding="utf-8")))
    assert shown, "the docs show no command"
    unknown = shown - set(COMMANDS)
    assert not unknown, f"docs show commands the CLI does not have: {sorted(unknown)}"
    for name in sorted(shown):
        out = subprocess.run([sys.executable, "-m", "hand_rig", name, "--help"], cwd=ROOT,
                             capture_output=True, text=True)
        assert out.returncode == 0 and "usage:" in out.stdout, (name, out.stderr)
