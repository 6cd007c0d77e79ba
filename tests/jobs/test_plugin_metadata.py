"""A plugin's distribution name and version, read from METADATA's header lines, are what the full parse says."""

from __future__ import annotations

import importlib.metadata as md
import json

from emgpost.jobs import manifest, plugins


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


def test_the_manifest_versions_are_importlib_metadata_s_without_importing_it() -> None:
    import subprocess
    import sys

    names = (*manifest.DEPENDENCIES, "emgpost", "rosbags", "no-such-distribution-xyz")
    code = (
        "import sys, json; from emgpost.jobs import manifest; "
        f"v = [manifest.version_of(n) for n in {names[:-1]!r}]; m = 'importlib.metadata' in sys.modules; "
        f"v.append(manifest.version_of({names[-1]!r})); print(json.dumps([v, m]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    got, imported = json.loads(out)

    def want(n: str) -> str | None:
        try:
            return md.version(n)
        except md.PackageNotFoundError:
            return None

    assert got == [want(n) for n in names]
    assert got[-1] is None and all(got[:-1])
    assert not imported  # a missing one is importlib.metadata's to confirm
