"""The dataset store: name validation, atomic writes, manifests that vouch for complete data."""

from __future__ import annotations

import hashlib
import json
import os

import pytest

from rlhab.errors import StoreError
from rlhab.store import Store, atomic_path, atomic_write_json, default_home, validate_name


def _leftovers(folder):
    """Temporary files an interrupted write might leave behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") or p.suffix == ".part")


# ---- names ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["era5-july", "embedded-sw-us-july-truth", "a", "A.b_c-1", "2023.07"])
def test_plain_names_are_accepted(name):
    assert validate_name(name) == name


@pytest.mark.parametrize(
    "name",
    ["..", "../etc", "a/../../b", "a/b", "/etc/passwd", "a\\b", "", ".hidden", "a..b", "-rf", "x" * 129, "sp ace", "nul\x00", "ü"],
)
def test_names_that_could_escape_the_store_are_refused(name):
    with pytest.raises(StoreError) as info:
        validate_name(name)
    assert repr(name) in str(info.value) and "letters, digits" in str(info.value)


def test_store_paths_refuse_bad_names(tmp_path):
    store = Store(tmp_path)
    for call in (store.dataset_path, store.manifest_path, store.has_dataset, store.read_manifest):
        with pytest.raises(StoreError):
            call("../outside")
    with pytest.raises(StoreError):
        with store.new_dataset_file("/abs/path"):
            pass
    with pytest.raises(StoreError):
        store.new_run_dir("../runs", "x")
    assert list(tmp_path.iterdir()) == []  # nothing was created anywhere


def test_run_labels_are_sanitised_into_the_store(tmp_path):
    store = Store(tmp_path)
    run = store.new_run_dir("baseline", "../../my run/x")
    assert run.parent == tmp_path / "runs" / "baseline"
    assert ".." not in run.name and "/" not in run.name and " " not in run.name


def test_run_folders_are_unique_within_one_second(tmp_path):
    store = Store(tmp_path)
    runs = [store.new_run_dir("train", "same") for _ in range(3)]
    assert len(set(runs)) == 3 and all(r.is_dir() for r in runs)
    assert store.list_runs("train") == sorted(runs)


# ---- home -------------------------------------------------------------------------------------
def test_rlhab_home_sets_the_store_root(tmp_path, monkeypatch):
    monkeypatch.setenv("RLHAB_HOME", str(tmp_path / "home"))
    assert default_home() == tmp_path / "home"
    assert Store.default().datasets_dir == tmp_path / "home" / "datasets"
    assert Store.default().runs_dir == tmp_path / "home" / "runs"


def test_default_home_is_the_users_cache_dir(monkeypatch):
    import platformdirs

    monkeypatch.delenv("RLHAB_HOME", raising=False)
    assert str(default_home()) == platformdirs.user_cache_dir("rlhab")


# ---- atomic writes ------------------------------------------------------------------------------
def test_atomic_path_renames_only_on_success(tmp_path):
    final = tmp_path / "sub" / "data.bin"
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp != final
        tmp.write_bytes(b"complete")
        assert not final.exists()  # invisible until the block finishes
    assert final.read_bytes() == b"complete"
    assert _leftovers(final.parent) == []


@pytest.mark.parametrize("interruption", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_interrupted_write_leaves_no_partial_file(tmp_path, interruption):
    final = tmp_path / "data.bin"
    with pytest.raises(type(interruption)):
        with atomic_path(final) as tmp:
            tmp.write_bytes(b"half")
            raise interruption
    assert not final.exists()
    assert _leftovers(tmp_path) == []


def test_interrupted_rewrite_keeps_the_old_file(tmp_path):
    final = tmp_path / "manifest.json"
    atomic_write_json(final, {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(final) as tmp:
            tmp.write_text('{"v": 2, "trunc')
            raise RuntimeError("killed")
    assert json.loads(final.read_text()) == {"v": 1}
    assert _leftovers(tmp_path) == []


def test_atomic_write_json_is_readable_json(tmp_path):
    final = tmp_path / "x.json"
    atomic_write_json(final, {"b": [1, 2], "a": "é"})
    assert json.loads(final.read_text(encoding="utf-8")) == {"a": "é", "b": [1, 2]}


# ---- datasets and manifests -------------------------------------------------------------------
def _register(store, name, payload=b"netcdf bytes", **manifest):
    with store.new_dataset_file(name) as tmp:
        tmp.write_bytes(payload)
        return store.register_dataset(name, tmp, {"source": "test", **manifest})


def test_registered_dataset_has_a_manifest_with_its_sha256(tmp_path):
    store = Store(tmp_path)
    path = _register(store, "era5-test", request={"year": 2023})
    assert path == tmp_path / "datasets" / "era5-test.nc"
    man = store.read_manifest("era5-test")
    assert man["sha256"] == hashlib.sha256(b"netcdf bytes").hexdigest()
    assert man["bytes"] == len(b"netcdf bytes")
    assert man["source"] == "test" and man["request"] == {"year": 2023} and man["name"] == "era5-test"
    assert "created" in man and "rlhab_version" in man
    assert store.has_dataset("era5-test") and store.has_dataset("era5-test", verify=True)
    assert [d["name"] for d in store.list_datasets()] == ["era5-test"]
    assert _leftovers(store.datasets_dir) == []


def test_reregistering_replaces_data_and_manifest_together(tmp_path):
    store = Store(tmp_path)
    _register(store, "d", b"old")
    _register(store, "d", b"new data")
    assert store.dataset_path("d").read_bytes() == b"new data"
    assert store.has_dataset("d", verify=True)


def test_interrupted_dataset_write_registers_nothing(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(RuntimeError):
        with store.new_dataset_file("d") as tmp:
            tmp.write_bytes(b"half a netcdf")
            raise RuntimeError("download dropped")
    assert not store.has_dataset("d")
    assert list(store.datasets_dir.iterdir()) == []


def test_data_without_manifest_is_not_complete(tmp_path):
    store = Store(tmp_path)
    store.datasets_dir.mkdir(parents=True)
    store.dataset_path("orphan").write_bytes(b"data")
    assert not store.has_dataset("orphan") and not store.has_dataset("orphan", verify=True)
    assert store.list_datasets() == []


def test_manifest_without_data_is_not_complete(tmp_path):
    store = Store(tmp_path)
    _register(store, "gone")
    os.remove(store.dataset_path("gone"))
    assert not store.has_dataset("gone")
    assert store.list_datasets() == []


def test_wrong_sha256_is_caught_by_verify(tmp_path):
    store = Store(tmp_path)
    _register(store, "d", b"original")
    store.dataset_path("d").write_bytes(b"originaX")  # same size, different bytes
    assert store.has_dataset("d")  # the cheap check only looks for both files
    assert not store.has_dataset("d", verify=True)


def test_corrupt_manifest_is_not_complete_and_read_names_it(tmp_path):
    store = Store(tmp_path)
    _register(store, "d")
    store.manifest_path("d").write_text('{"sha256": "ab')
    assert not store.has_dataset("d", verify=True)
    with pytest.raises(StoreError, match="corrupt"):
        store.read_manifest("d")
    store.manifest_path("d").write_text("[1, 2]")  # JSON, but not a manifest
    assert not store.has_dataset("d", verify=True)


def test_missing_dataset_manifest_read_names_the_dataset(tmp_path):
    with pytest.raises(StoreError, match=r"'nothing' is not in the store"):
        Store(tmp_path).read_manifest("nothing")
