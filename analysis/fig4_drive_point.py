"""Fig. 4 analog: drive-point receptance 0-550 Hz with Eq. 8 noise, and all 28 FRFs of case 1 vs case 7.

Run: ``.venv/bin/python analysis/fig4_drive_point.py [--out DIR] [--seed N]``.
Writes ``fig4_drive_point_case7.png`` and ``fig4b_all_frfs_case1_vs_case7.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bayespelvis.frf.data import simulate
from bayespelvis.modal.fixed_point import fixed_point_modes
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import CASES
from bayespelvis.plots.frf import plot_drive_point, plot_frf_overview


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/analysis", help="output folder")
    parser.add_argument("--seed", type=int, default=2007)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    rng = np.random.default_rng(args.seed)
    theta7 = CASES[7].theta(model)
    noisy7 = simulate(model, theta7, "modal", noise=True, rng=rng, meta={"case": 7, "seed": args.seed})
    clean7 = simulate(model, theta7, "modal")
    modes = fixed_point_modes(model, theta7)
    fig = plot_drive_point(
        noisy7,
        reference=clean7,
        modes_hz=modes.frequency_hz,
        title="Drive-point receptance with Eq. 8 noise, case 7 (f_k = f_c = 1)",
    )
    fig.savefig(out / "fig4_drive_point_case7.png", dpi=130)
    clean1 = simulate(model, CASES[1].theta(model), "modal")
    fig = plot_frf_overview(
        [clean1, clean7],
        ["case 1 (f_k = f_c = 0)", "case 7 (f_k = f_c = 1)"],
        title="All 28 receptances, case 1 vs case 7",
    )
    fig.savefig(out / "fig4b_all_frfs_case1_vs_case7.png", dpi=130)
    print(f"noise g = {noisy7.noise_g:.3e} m/N; figures in {out}/")


if __name__ == "__main__":
    main()
