"""The kit's own metadata: an install that prints no deprecation warning of ours, and the
pieces a notebook user needs (progress bars as widgets)."""

import importlib.metadata
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_license_is_an_spdx_string_with_a_setuptools_that_reads_it():
    """``license = {text = ...}`` makes setuptools >= 77 print a screen of deprecation warnings
    at every install; the SPDX string needs setuptools 77 in the build environment."""
    assert isinstance(PROJECT["project"]["license"], str)
    for name in PROJECT["project"].get("license-files", []):
        assert (ROOT / name).is_file(), name
    (req,) = [r for r in PROJECT["build-system"]["requires"] if r.startswith("setuptools")]
    assert int(re.search(r">=\s*(\d+)", req).group(1)) >= 77
    assert not any("License ::" in c for c in PROJECT["project"].get("classifiers", []))


def test_every_pin_of_the_project_is_what_is_installed_and_the_environment_file_agrees():
    pins = dict(d.split("==") for d in PROJECT["project"]["dependencies"] if "==" in d)
    assert "ipywidgets" in pins   # tqdm.auto in a notebook: a widget, not "IProgress not found"
    for name, version in pins.items():
        assert importlib.metadata.version(name).split("+")[0] == version, name   # torch: 2.13.0+cpu
    conda = (ROOT / "environment.yml").read_text()
    assert [n for n in pins if f"{n}=={pins[n]}" not in conda] == []


def test_every_shipped_checkpoint_is_in_the_manifest_and_matches_it():
    """What a fresh clone holds of the chain's artifacts (checkpoints/, their histories and
    DAgger records) is each recorded in data_manifest.json, and `dgmap manifest verify` finds
    every one as recorded (the data and runs it lists are not in a clone: not made yet)."""
    import subprocess

    from dgmap import manifest

    shipped = subprocess.run(["git", "ls-files", "checkpoints"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    entries = manifest.entries(ROOT / "data_manifest.json")
    recorded = {e["path"]: e["name"] for e in entries}
    assert shipped and [f for f in shipped if f not in recorded] == []
    mine = [recorded[f] for f in shipped]
    assert manifest.verify(ROOT / "data_manifest.json", mine) == []
    stale = [e["path"] for e in entries if e["path"].startswith("checkpoints/") and e["path"] not in shipped]
    assert stale == []                                    # no entry for a checkpoint no longer shipped
