"""Fig. 12: Eq. 6 along one-parameter sweeps (-20..+20 %) for all 20 parameters, case 7, and why it has minima.

Run: ``.venv/bin/python analysis/update_landscape.py [--out DIR] [--points N]``.
Writes ``fig12_landscape_all.png`` (20 panels), ``fig12_landscape_paper.png`` (the paper's four parameters,
with every crossing of a modal frequency with a grid line), ``update_landscape.json`` (minima, walls, crossings).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.signal import find_peaks

from bayespelvis.frf.data import simulate
from bayespelvis.frf.grids import UPDATING_GRID
from bayespelvis.modal.exact import exact_poles
from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.plots.update import plot_landscape
from bayespelvis.update.landscape import line_crossings, mode_gaps, parameter_sweeps

PAPER = ("m_ili_L", "m_sac", "k_il_L", "k_ps_L")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/update", help="output folder")
    parser.add_argument("--points", type=int, default=401, help="points per sweep (odd)")
    parser.add_argument("--case", type=int, default=7)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    truth = get_case(args.case).theta(model)
    data = simulate(model, truth, "updating")
    sweep = parameter_sweeps(model, data, truth, n_points=args.points)
    lines = UPDATING_GRID.frequency_hz
    ep = exact_poles(model, truth)
    f_true = ep.frequency_hz[:18]
    sigma_hz = -ep.upper.real[:18] / (2 * np.pi)
    step = float(sweep.offset[1] - sweep.offset[0])
    record: dict[str, object] = {
        "case": args.case,
        "true_frequency_hz": f_true.tolist(),
        "true_sigma_hz": sigma_hz.tolist(),
        "distance_to_nearest_line_hz": (f_true - lines[np.argmin(np.abs(f_true[:, None] - lines), axis=1)]).tolist(),
        "parameters": {},
    }
    crossings = {}
    for name in sweep.names:
        i = sweep.names.index(name)
        y = sweep.cost[i]
        walls, _ = find_peaks(np.log(y), prominence=0.01)
        cr = line_crossings(model, sweep, name, lines, stride=2)
        crossings[name] = cr
        explained = [any(abs(c.offset - sweep.offset[k]) <= 2.5 * step for c in cr) for k in walls]
        within_1pct = [any(abs(c.offset - sweep.offset[k]) <= 0.01 for c in cr) for k in walls]
        record["parameters"][name] = {  # type: ignore[index]
            "minima_percent": [round(100 * float(sweep.offset[k]), 2) for k in sweep.minima[i]],
            "minima_cost": [float(y[k]) for k in sweep.minima[i]],
            "walls_percent": [round(100 * float(sweep.offset[k]), 2) for k in walls],
            "walls_explained_by_a_line_crossing": explained,
            "walls_with_a_line_crossing_within_1_percent": within_1pct,
            "crossings": [(round(100 * c.offset, 2), c.mode, c.line_hz) for c in cr],
        }
    gaps = {n: mode_gaps(model, sweep, n, stride=8) for n in PAPER}
    record["close_pairs"] = {n: {f"{a}/{b}": v for (a, b), v in g.items()} for n, g in gaps.items()}
    record["spurious"] = list(sweep.spurious)
    fig = plot_landscape(sweep, ncols=5, title=f"Case {args.case}: Eq. 6 along one-parameter sweeps (56 lines)")
    fig.savefig(out / "fig12_landscape_all.png", dpi=110)
    fig = plot_landscape(
        sweep,
        names=PAPER,
        crossings={n: crossings[n] for n in PAPER},
        ncols=2,
        decades=3.5,
        title="Case 7, the paper's Fig. 12 parameters: every wall is a mode (number on top) crossing a 10 Hz line",
    )
    fig.savefig(out / "fig12_landscape_paper.png", dpi=120)
    (out / "update_landscape.json").write_text(json.dumps(record, indent=1))
    n_walls = sum(len(v["walls_percent"]) for v in record["parameters"].values())  # type: ignore[union-attr]
    n_expl = sum(sum(v["walls_explained_by_a_line_crossing"]) for v in record["parameters"].values())  # type: ignore[union-attr]
    print(f"parameters with local minima away from the truth: {', '.join(sweep.spurious)}")
    n_1 = sum(sum(v["walls_with_a_line_crossing_within_1_percent"]) for v in record["parameters"].values())  # type: ignore[union-attr]
    print(f"walls (local maxima) with a mode crossing a grid line within 2.5 sweep steps: {n_expl}/{n_walls}")
    print(f"walls with a mode crossing a grid line within 1 % of the parameter: {n_1}/{n_walls}")
    for n in PAPER:
        p = record["parameters"][n]  # type: ignore[index]
        print(f"{n}: minima at {p['minima_percent']} %, walls at {p['walls_percent']} %")
    print(f"close pairs (smallest gap along the sweep, Hz): {record['close_pairs']}")
    print(f"figures and JSON in {out}/")


if __name__ == "__main__":
    main()
