"""Issue 24, defect 9b: building the embedded winds on a full disk is one line naming the store's
folder and that the disk is full (netCDF4 reports it as RuntimeError('NetCDF: HDF error'))."""

from __future__ import annotations

import os
from types import SimpleNamespace

import pytest
import xarray as xr
from typer.testing import CliRunner

from rlhab.cli.main import app
from rlhab.errors import StoreError
from rlhab.winds import layout


@pytest.fixture()
def full_disk(monkeypatch):
    """A file system with no room left: netCDF writes a little, then fails as HDF5 does; statvfs says 0 bytes free."""
    real_statvfs = os.statvfs
    state = {"free": 0}

    def to_netcdf(self, path, *a, **kw):
        with open(path, "wb") as fh:
            fh.write(b"\x89HDF\r\n\x1a\n")
        raise RuntimeError("NetCDF: HDF error")

    def statvfs(path):
        st = real_statvfs(path)
        return SimpleNamespace(f_bavail=state["free"], f_frsize=st.f_frsize)

    monkeypatch.setattr(xr.Dataset, "to_netcdf", to_netcdf)
    monkeypatch.setattr(layout.os, "statvfs", statvfs)
    return state


def test_building_the_embedded_winds_on_a_full_disk_is_one_line(tmp_path, monkeypatch, full_disk):
    home = tmp_path / "home"
    monkeypatch.setenv("RLHAB_HOME", str(home))
    result = CliRunner().invoke(app, ["baseline", "-n", "1", "--set", "episode.steps=5", "--out", str(tmp_path / "run")])
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and "Traceback" not in result.output, result.output
    assert str(home / "datasets") in lines[0] and "the disk is full" in lines[0], lines[0]
    assert [p.name for p in (home / "datasets").iterdir()] == []  # no half-written file, no manifest
    assert not (tmp_path / "run").exists()


def test_a_netcdf_failure_with_room_left_says_so_without_blaming_the_disk(tmp_path, full_disk):
    full_disk["free"] = 10**12
    ds = xr.Dataset({"u": ("x", [1.0])})
    with pytest.raises(StoreError) as err:
        layout._write_netcdf(ds, tmp_path / "w.nc", "dataset w")
    assert "disk is full" not in str(err.value) and "netCDF library failed: NetCDF: HDF error" in str(err.value)


def test_an_enospc_from_netcdf_is_a_full_disk_too(tmp_path, monkeypatch):
    import errno

    def to_netcdf(self, path, *a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", to_netcdf)
    with pytest.raises(StoreError, match="the disk is full"):
        layout._write_netcdf(xr.Dataset({"u": ("x", [1.0])}), tmp_path / "w.nc", "dataset w")
