"""The version is written in three places (the package, its metadata, the citation file)
and the changelog has its entry: all four agree."""

import pathlib
import re
import drinsgen

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_one_version_everywhere_with_its_changelog_entry():
    project = re.search(r'^version = "([^"]+)"$', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    citation = re.search(r"^version: (\S+)$", (ROOT / "CITATION.cff").read_text(), re.M).group(1)
    assert drinsgen.__version__ == project == citation
    entry = re.search(rf"^## {re.escape(project)} — \S+ — data version (\d+)$",
                      (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert entry, f"CHANGELOG.md has no '## {project} — <date> — data version N' entry"
    assert int(entry.group(1)) == drinsgen.DATA_VERSION


def test_the_data_version_began_with_the_release_that_says_so():
    """``DATA_VERSION_SINCE`` is the oldest changelog entry of the current data version (the
    cards name a dataset of any release since by the data version alone)."""
    entries = re.findall(r"^## (\S+) — \S+ — data version (\d+)$", (ROOT / "CHANGELOG.md").read_text(), re.M)
    same = [v for v, d in entries if int(d) == drinsgen.DATA_VERSION]
    assert same and same[-1] == drinsgen.DATA_VERSION_SINCE  # newest first: the last is the oldest
    assert entries[len(same)][0] != drinsgen.DATA_VERSION_SINCE and int(entries[len(same)][1]) != drinsgen.DATA_VERSION
