"""benchmarks/bench_compare.py picks its default base: the release tag, else the commit CHANGELOG's latest release
section names (a clone without tags). The timing itself is a benchmark, never a test."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import bench_compare  # noqa: E402

CHANGELOG = """# Changelog

## [Unreleased]

### Added
- something (commit 1111111 is not a release)

## [0.3.0] - 2027-01-05

The base for speed comparisons: everything up to stop 25 (commit abcdef0).

## [0.2.0] - 2026-12-22

The base for speed comparisons (`git tag v0.2.0`): everything landed up to stop 20 (commit 6e587d1).
"""


def test_the_fallback_base_is_the_latest_release_commit():
    assert bench_compare.release_commit(CHANGELOG) == "abcdef0"
    assert bench_compare.release_commit(CHANGELOG.replace(" (commit abcdef0)", "")) is None  # not an older one
    assert bench_compare.release_commit("# Changelog\n\n## [Unreleased]\n") is None


def test_this_changelog_names_its_release_commit():
    text = (Path(__file__).resolve().parent.parent / "CHANGELOG.md").read_text()
    commit = bench_compare.release_commit(text)
    assert commit is not None and len(commit) >= 7 and int(commit, 16) >= 0
