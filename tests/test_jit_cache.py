"""The numba cache guard: cached kernels compiled from other kernel sources are dropped (see kernels/jit.py)."""

from collapsecli.kernels import jit


def test_stale_cache_is_dropped_and_restamped(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, "_cache_folder", lambda: tmp_path)
    (tmp_path / "collision.collide-1.py311.nbi").write_text("stale index")
    (tmp_path / "collision.collide-1.py311.1.nbc").write_text("stale code")
    (tmp_path / "collapse-kernels.sha256").write_text("an older digest")
    jit.guard_cache()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["collapse-kernels.sha256"]
    assert (tmp_path / "collapse-kernels.sha256").read_text() == jit._sources_digest()


def test_current_cache_is_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, "_cache_folder", lambda: tmp_path)
    (tmp_path / "collapse-kernels.sha256").write_text(jit._sources_digest())
    (tmp_path / "kept.nbi").write_text("index")
    jit.guard_cache()
    assert (tmp_path / "kept.nbi").exists()
