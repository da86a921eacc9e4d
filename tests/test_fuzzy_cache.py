"""The fuzzy table's on-disk cache: a hit equals a fresh build; anything wrong is rebuilt."""

from __future__ import annotations

import numpy as np

from controllers.fuzzy import PAPER_RULES, TABLE_CACHE_ENV, build_table, cached_table

N = 25  # n - 1 a multiple of 12; small, so each build takes milliseconds


def _only_file(folder):
    files = list(folder.glob("fuzzy-*.npz"))
    assert len(files) == 1
    return files[0]


def test_cache_hit_equals_fresh_build(tmp_path, monkeypatch):
    monkeypatch.setenv(TABLE_CACHE_ENV, str(tmp_path))
    fresh = build_table(PAPER_RULES, N)
    first = cached_table(PAPER_RULES, N)  # builds and writes
    path = _only_file(tmp_path)
    stamp = path.stat().st_mtime_ns
    second = cached_table(PAPER_RULES, N)  # reads
    assert path.stat().st_mtime_ns == stamp  # not rewritten
    np.testing.assert_array_equal(first, fresh)
    np.testing.assert_array_equal(second, fresh)


def test_other_rules_get_their_own_file(tmp_path, monkeypatch):
    monkeypatch.setenv(TABLE_CACHE_ENV, str(tmp_path))
    cached_table(PAPER_RULES, N)
    other = dict(PAPER_RULES) | {("ZE", "ZE"): "PB"}
    np.testing.assert_array_equal(cached_table(other, N), build_table(other, N))
    assert len(list(tmp_path.glob("fuzzy-*.npz"))) == 2


def test_corrupt_or_tampered_files_are_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv(TABLE_CACHE_ENV, str(tmp_path))
    fresh = build_table(PAPER_RULES, N)
    cached_table(PAPER_RULES, N)
    path = _only_file(tmp_path)
    path.write_bytes(b"not a table")
    np.testing.assert_array_equal(cached_table(PAPER_RULES, N), fresh)
    with np.load(path) as data:
        digest = str(data["sha256"])
    np.savez(path, table=fresh + 1e-9, sha256=digest)  # content no longer matches its checksum
    np.testing.assert_array_equal(cached_table(PAPER_RULES, N), fresh)


def test_empty_setting_disables_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(TABLE_CACHE_ENV, "")
    monkeypatch.chdir(tmp_path)
    np.testing.assert_array_equal(cached_table(PAPER_RULES, N), build_table(PAPER_RULES, N))
    assert not list(tmp_path.rglob("fuzzy-*.npz"))
