"""What every project carries: the licence text, a citation and a changelog, each true to the project."""

from __future__ import annotations

import hashlib
import re
import tomllib

import pytest

from ..conftest import ROOT, SHARED

# The md5 of the Apache-2.0 text as apache.org publishes it (LICENSE-2.0.txt): a licence file edited by hand, or
# another licence, fails here, not in a lawyer's office.
APACHE_2_MD5 = "3b83ef96387f14655fc854ddc3c6bd57"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_licence_is_the_apache_2_text_and_pyproject_says_so() -> None:
    text = (ROOT / "LICENSE").read_bytes()
    assert hashlib.md5(text).hexdigest() == APACHE_2_MD5
    assert PYPROJECT["project"]["license"] == {"text": "Apache-2.0"}


def test_citation_cites_the_paper_and_the_software() -> None:
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == PYPROJECT["project"]["version"] and cff["license"] == "Apache-2.0"
    paper = cff["preferred-citation"]
    assert paper["journal"] == "IEEE Transactions on Robotics" and paper["year"] == 2023
    assert [a["family-names"] for a in paper["authors"]] == [
        "Biagiotti",
        "Meattini",
        "Chiaravalli",
        "Palli",
        "Melchiorri",
    ]
    md = SHARED / "paper" / "biagiotti-2023-semg-pbd.md"
    if md.exists():  # the DOI is the one the paper prints
        assert f"Digital Object Identifier {paper['doi']}" in md.read_text()


def test_changelog_names_the_version_pyproject_builds() -> None:
    log = (ROOT / "CHANGELOG.md").read_text()
    versions = re.findall(r"^## \[[^\]]+\](?: — (\S+))?", log, flags=re.M)
    assert versions and versions[0] == PYPROJECT["project"]["version"]
