"""Sampling runs on disk: the ArviZ DataTree as netCDF (h5netcdf), written atomically.

Reading a run back for reports is :func:`bayespelvis.bayes.runs.load_run` (the Bayes layer knows what a run holds;
``io`` imports nothing above it).
"""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

from bayespelvis.io.files import atomic_output

__all__ = ["save_datatree"]


def save_datatree(dt: xr.DataTree, path: str | os.PathLike[str]) -> Path:
    """Write a DataTree to netCDF (h5netcdf) through a temporary file moved in place (never a truncated file).

    Parameters
    ----------
    dt : xarray.DataTree
    path : str or path-like
        Destination; a regular file of that name is replaced.

    Returns
    -------
    Path
        The file written (as given).

    Raises
    ------
    ParameterError
        If ``path`` exists and is not a regular file, or cannot be written
        (:func:`bayespelvis.io.files.atomic_output`).
    """
    with atomic_output(path, "netCDF file") as tmp:
        dt.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)
