"""A plugin's distribution name and version, read from METADATA's header lines, are what the full parse says."""

from __future__ import annotations

import importlib.metadata as md

from emgpost.jobs import plugins


def test_name_and_version_of_every_installed_distribution_match_the_full_parse() -> None:
    dists = list(md.distributions())
    assert len(dists) > 10
    for dist in dists:
        assert plugins._name_version(dist) == (dist.metadata["Name"], dist.metadata["Version"]), dist


class _NoHeader:
    """A distribution whose METADATA lacks a Version line: the full parse answers."""

    metadata = {"Name": "odd", "Version": "9"}

    def read_text(self, name: str) -> str:
        return "Metadata-Version: 2.1\nName: odd\n\nVersion: not a header\n"


def test_a_header_without_both_fields_falls_back_to_the_full_parse() -> None:
    assert plugins._name_version(_NoHeader()) == ("odd", "9")
