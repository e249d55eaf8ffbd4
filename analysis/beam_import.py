"""Importer: the two measured beam sets (ASCII text, MATLAB) to UFF 58, as measured (roving hammer).

Run: ``.venv/bin/python analysis/beam_import.py [--out DIR]`` writes ``beam_freefree.uff`` and ``beam_ruler.uff``.

Both sets are roving-hammer tests: one accelerometer, the hammer at each point. The files hold one dataset 58
per FRF exactly as measured, ``rsp_node`` the accelerometer's node and ``ref_node`` the hammer's (the form of
pyuff's own example, ``docs/source/showcase.rst``); :func:`bayespelvis.io.uff.read_uff` reads such a file by
reciprocity as responses at the hammer's nodes for a force at the accelerometer (what the beam family's
``roving_hammer`` layout computes). ``id1`` is the model's output label (``p2.z``: the hammer at ``p2``,
direction z = UFF direction 3), ``id3`` the noise amplitude ``g=`` (m/s^2/N, accelerance) estimated below, the
abscissa Hz, the ordinate acceleration (m/s^2, as the sources state "accelerance"; the ruler's units are not
stated) over force (N).

- ``pyuff-meas-point/meas_point_{1,2,3}.txt``: response node 1, hammer nodes 1-3, 0-1000 Hz at 1 Hz (the
  0 Hz line is dropped: it is undefined for a receptance).
- ``pydvma-ruler/ruler_grid_acc_3.mat``: ``yspec`` (16385 x 10), ``f = rfftfreq(32768, 1 / 20000)``; the name
  says the accelerometer sits at grid point 3 and the hammer visits the 10 grid points (an assumption: the
  file does not say). Lines above ``f_max_hz`` are dropped (the models stop at 1 kHz).

Noise ``g``: the files carry none, and the beam models' few outputs do not over-determine their dofs, so the
model-free estimate of ``diagnose`` is not available. ``g`` is estimated from the roughness of the FRFs as
measured (accelerance): the second difference along frequency of a lightly damped FRF on a fine grid is noise
except at the peaks, so ``g = 1.4826 median|d2 H| / sqrt(6)`` (``d2 H = H[k-1] - 2 H[k] + H[k+1]`` has 6 times
the variance of one line; the median ignores the peaks), over the band that is fitted. The roughness is nearly
flat in accelerance (free-free beam, per 250 Hz band from 20 to 1000 Hz: 4.2e-3, 4.7e-3, 5.7e-3, 7.1e-3 m/s^2/N,
a factor 1.7; the same in receptance: 6.7e-9 ... 2.5e-10 m/N, a factor 27): the model files say
``noise_kind = "accelerance"``, and ``g=`` is the amplitude in the file's own unit.
"""

from __future__ import annotations

import argparse
import gc
import warnings
from pathlib import Path

import numpy as np
import pyuff
from scipy.io import loadmat

__all__ = ["noise_from_roughness", "ruler_to_uff", "txt_beam_to_uff", "write_roving_hammer_uff"]

REAL = Path(__file__).parents[1] / "tests" / "data" / "realdata"
#: UFF 58 codes: function type FRF, abscissa frequency, ordinate acceleration, denominator force.
_FRF, _FREQUENCY, _ACCELERATION, _FORCE = 4, 18, 12, 13


def noise_from_roughness(frequency_hz: np.ndarray, accelerance: np.ndarray, band: tuple[float, float]) -> float:
    """Noise amplitude ``g`` (m/s^2/N) of the accelerances in ``band`` from their second differences (module doc).

    Parameters
    ----------
    frequency_hz : (n_freq,) ndarray, Hz
    accelerance : (n_frf, n_freq) complex ndarray, m/s^2/N
    band : (float, float), Hz

    Returns
    -------
    float
        ``g`` of Eq. 8 (``|e| = g |n|``, real and imaginary parts of variance ``g^2 / 2``), m/s^2/N.
    """
    sel = (frequency_hz >= band[0]) & (frequency_hz <= band[1])
    h = accelerance[:, sel]
    d2 = h[:, :-2] - 2 * h[:, 1:-1] + h[:, 2:]
    parts = np.concatenate([d2.real.ravel(), d2.imag.ravel()])
    sd_component = 1.4826 * np.median(np.abs(parts)) / np.sqrt(6.0)  # per real component of one line
    return float(np.sqrt(2.0) * sd_component)


def write_roving_hammer_uff(
    path: Path,
    frequency_hz: np.ndarray,
    accelerance: np.ndarray,
    sensor_node: int,
    hammer_nodes: list[int],
    labels: list[str],
    g: float,
    name: str,
) -> Path:
    """One dataset 58 per FRF, response at ``sensor_node`` (direction 3), reference at each hammer node.

    Parameters
    ----------
    path : Path
    frequency_hz : (n_freq,) ndarray, Hz
    accelerance : (n_frf, n_freq) complex ndarray, m/s^2/N
    sensor_node : int
    hammer_nodes : list of int
        One per FRF.
    labels : list of str
        ``id1`` of each FRF: the model's output label.
    g : float, m/N
        Noise amplitude written as ``g=`` on ID line 3.
    name : str
        Provenance (ID line 2).
    """
    sets = []
    for i, node in enumerate(hammer_nodes):
        sets.append(
            pyuff.prepare_58(
                binary=0,  # ASCII 58 (the binary 58b of pyuff 2.5 ends without the newline the reader expects)
                func_type=_FRF,
                id1=labels[i],
                id2=f"model={name}",
                id3=f"g={g!r}",
                id4=f"kind=accelerance n_frf={len(hammer_nodes)}",
                rsp_node=sensor_node,
                rsp_dir=3,
                ref_node=node,
                ref_dir=3,
                rsp_ent_name="beam",
                ref_ent_name="beam",
                abscissa_spacing=1,
                abscissa_spec_data_type=_FREQUENCY,
                ordinate_spec_data_type=_ACCELERATION,
                orddenom_spec_data_type=_FORCE,
                data=accelerance[i].astype(np.complex128),
                x=frequency_hz.astype(np.float64),
            )
        )
    if path.exists():
        path.unlink()
    with warnings.catch_warnings():
        # pyuff reopens the file for each binary 58b block and drops the handle; collecting it flushes the
        # last block (the same as bayespelvis.io.uff.write_uff)
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(sets, mode="overwrite")
        gc.collect()
    return path


def txt_beam_to_uff(out: Path, band: tuple[float, float] = (20.0, 1000.0)) -> Path:
    """The free-free beam (pyuff ``meas_point_*.txt``) as ``out``; hammer nodes 1-3 are the model's p1-p3."""
    f = np.arange(1001.0)
    h = np.array([np.genfromtxt(REAL / "pyuff-meas-point" / f"meas_point_{i}.txt", dtype=complex) for i in (1, 2, 3)])
    f, h = f[1:], h[:, 1:]
    g = noise_from_roughness(f, h, band)
    return write_roving_hammer_uff(out, f, h, 1, [1, 2, 3], ["p1.z", "p2.z", "p3.z"], g, "beam-freefree")


def ruler_to_uff(out: Path, f_max_hz: float = 1000.0, band: tuple[float, float] = (20.0, 1000.0)) -> Path:
    """The clamped ruler (pydvma MAT file) as ``out``; hammer nodes 1-10 are the model's g1-g10, sensor node 3."""
    m = loadmat(REAL / "pydvma-ruler" / "ruler_grid_acc_3.mat")
    f = np.fft.rfftfreq(32768, 1 / 20000)
    h = np.asarray(m["yspec"]).T
    keep = (f > 0) & (f <= f_max_hz)
    f, h = f[keep], h[:, keep]
    g = noise_from_roughness(f, h, band)
    labels = [f"g{i}.z" for i in range(1, 11)]
    return write_roving_hammer_uff(out, f, h, 3, list(range(1, 11)), labels, g, "beam-ruler")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/beam")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for p in (txt_beam_to_uff(out / "beam_freefree.uff"), ruler_to_uff(out / "beam_ruler.uff")):
        print(p)


if __name__ == "__main__":
    main()
