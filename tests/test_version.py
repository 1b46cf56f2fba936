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
