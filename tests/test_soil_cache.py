"""The on-disk soil cache: a warm entry gives exactly the built model; damaged, disabled and
unwritable caches fall back to building."""
from __future__ import annotations

import numpy as np
import pytest

from railcosim.cosim.soil import static_response
from railcosim.io import soil_cache
from railcosim.model.soil import SOIL_PRESETS, soil_model

PARAMS = SOIL_PRESETS["stiff"].with_(radius=8.0, target_frequency=12.0)
X = (np.arange(5) - 2) * 0.6


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("RAILCOSIM_CACHE", raising=False)
    return tmp_path / "cache"


def counting_build():
    calls = []

    def build(params, x):
        calls.append(1)
        model = soil_model(params, x)
        static_response(model)
        return model
    return build, calls


def same(a, b):
    for name in ("T", "M", "K", "C"):
        A, B = getattr(a, name), getattr(b, name)
        assert A.shape == B.shape and (A != B).nnz == 0, name
    np.testing.assert_array_equal(a.footing, b.footing)
    np.testing.assert_array_equal(a.static, b.static)
    np.testing.assert_array_equal(a.ordering, b.ordering)
    assert a.footprints == b.footprints
    xy = np.array([[0.3, 0.0], [1.0, 2.0]])
    assert (a.probe_matrix(xy) != b.probe_matrix(xy)).nnz == 0


def test_warm_entry_equals_built_model(folder):
    build, calls = counting_build()
    cold, hit0 = soil_cache.cached_soil_model(PARAMS, X, build)
    warm, hit1 = soil_cache.cached_soil_model(PARAMS, X, build)
    assert (hit0, hit1, len(calls)) == (False, True, 1)
    same(cold, warm)
    other, hit = soil_cache.cached_soil_model(PARAMS.with_(young_modulus=2e8), X, build)
    assert not hit and len(calls) == 2  # another soil: another key


def test_damaged_entry_is_rebuilt(folder):
    build, calls = counting_build()
    soil_cache.cached_soil_model(PARAMS, X, build)
    soil_cache.flush()  # stored in the background
    (entry,) = folder.glob("soil-*.npz")
    entry.write_bytes(entry.read_bytes()[:1000])  # truncated
    lines = []
    with soil_cache.reporting(lines.append):
        model, hit = soil_cache.cached_soil_model(PARAMS, X, build)
    assert not hit and len(calls) == 2
    assert lines[-1] == ("soil model: damaged on-disk cache entry, mesh and assembly "
                         f"(to replace {entry})")
    assert soil_cache.cached_soil_model(PARAMS, X, build)[1]  # stored again


def test_disabled_and_unwritable_cache(folder, monkeypatch):
    build, calls = counting_build()
    monkeypatch.setenv("RAILCOSIM_CACHE", "off")
    soil_cache.cached_soil_model(PARAMS, X, build)
    assert not folder.exists()
    monkeypatch.delenv("RAILCOSIM_CACHE")
    folder.parent.joinpath("file").write_text("not a folder")
    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(folder.parent / "file" / "cache"))
    model, hit = soil_cache.cached_soil_model(PARAMS, X, build)  # cannot be written: no error
    assert not hit and model.n_dofs > 0 and len(calls) == 2


def test_reports_hit_miss_and_path(folder, monkeypatch):
    """Inside ``reporting`` each look-up names its outcome and the entry's path."""
    build, _ = counting_build()
    lines = []
    with soil_cache.reporting(lines.append):
        soil_cache.cached_soil_model(PARAMS, X, build)
        soil_cache.cached_soil_model(PARAMS, X, build)
        monkeypatch.setenv("RAILCOSIM_CACHE", "off")
        soil_cache.cached_soil_model(PARAMS, X, build)
    soil_cache.cached_soil_model(PARAMS, X, build)  # outside: silent
    soil_cache.flush()
    (entry,) = folder.glob("soil-*.npz")
    assert lines == [f"soil model: on-disk cache miss, mesh and assembly (to be stored in {entry})",
                     f"soil model: on-disk cache hit, {entry}",
                     "soil model: mesh and assembly (on-disk cache off)"]
