"""PolyMAX + LSFD on the two measured data sets (tests/data/realdata), against the peer tool's numbers.

Run: ``.venv/bin/python analysis/identify_realdata.py [--out DIR]``. Writes ``realdata_<set>_<bands>.png``
(stabilization diagram over the CMIF) and ``identify_realdata.json``, and prints the modal tables with
the deviation from the peer's frequency nearest each identified mode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.io import loadmat

from bayespelvis.identify import polymax
from bayespelvis.identify._input import prepare
from bayespelvis.identify.indicators import cmif
from bayespelvis.plots.identify import plot_stabilization

REAL = Path(__file__).parents[1] / "tests" / "data" / "realdata"
PEER = {
    "beam": [51.52, 142.18, 278.66, 460.40, 687.17, 958.53],
    "ruler": [39.47, 108.57, 212.50, 352.28, 517.60, 551.18, 729.44, 823.31, 968.74],
}


def load(name: str) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    if name == "beam":
        f = np.arange(1001.0)
        files = [REAL / "pyuff-meas-point" / f"meas_point_{i}.txt" for i in (1, 2, 3)]
        return f, np.array([np.genfromtxt(p, dtype=complex) for p in files]), (5.0, 1000.0)
    m = loadmat(REAL / "pydvma-ruler" / "ruler_grid_acc_3.mat")
    return np.fft.rfftfreq(32768, 1 / 20000), m["yspec"].T, (3.0, 1000.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis/identify")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {}
    for name in ("beam", "ruler"):
        f, h, band = load(name)
        for bands in ("auto", None):
            r = polymax((f, h), band=band, kind="accelerance", order_max=60, subbands=bands)
            tag = "subbands" if bands else "oneband"
            b = prepare((f, h), band, kind="accelerance")
            fig = plot_stabilization(
                r,
                indicator=(b.frequency_hz, cmif(b)[0]),
                title=f"{name}: PolyMAX, band {band[0]:g}-{band[1]:g} Hz, {tag}, {r.n_modes} modes",
            )
            fig.savefig(out / f"realdata_{name}_{tag}.png", dpi=110)
            peer = np.array(PEER[name])
            rows = []
            print(f"\n{name} ({tag}): {r.n_modes} modes, {len(r.warnings)} warnings")
            print(f"{'mode':>4} {'f (Hz)':>10} {'zeta (%)':>9} {'sd f (Hz)':>10} {'peer (Hz)':>10} {'dev (%)':>8}")
            for k in range(r.n_modes):
                j = int(np.argmin(np.abs(peer - r.frequency_hz[k])))
                dev = 100 * (r.frequency_hz[k] / peer[j] - 1)
                near = abs(dev) < 2.0
                rows.append(
                    {
                        "frequency_hz": float(r.frequency_hz[k]),
                        "damping_ratio": float(r.damping_ratio[k]),
                        "std_frequency_hz": float(r.std_frequency_hz[k]),
                        "peer_hz": float(peer[j]) if near else None,
                        "deviation_pct": float(dev) if near else None,
                    }
                )
                print(
                    f"{k + 1:>4} {r.frequency_hz[k]:10.3f} {100 * r.damping_ratio[k]:9.4f} "
                    f"{r.std_frequency_hz[k]:10.2e} "
                    + (f"{peer[j]:10.2f} {dev:+8.3f}" if near else f"{'-':>10} {'':>8}")
                )
            dev_peer = [100 * (r.frequency_hz[np.argmin(np.abs(r.frequency_hz - p))] / p - 1) for p in peer]
            print("peer modes: deviation of our nearest mode (%):", np.round(dev_peer, 3).tolist())
            report[f"{name}_{tag}"] = {"modes": rows, "peer_deviation_pct": dev_peer, "warnings": list(r.warnings)}
    (out / "identify_realdata.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
