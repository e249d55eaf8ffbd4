"""Figs. 10-11: version A's bias when the data have frequency-dependent properties, against version B.

Run: ``.venv/bin/python analysis/update_version_a_bias.py [--out DIR] [--seed N] [--starts N]``.
Updates the 7 cases (Eq. 8 noise, one seed) with versions A and B (global search), computes the modal
tables of the updated models with the fixed-point solver (Eqs. 9-15) and compares with the truth.
Writes ``fig10_version_a.png``, ``fig10_version_b.png``, ``fig11_mac_version_a.png``,
``fig11_mac_version_b.png`` and ``update_version_a_bias.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from update_common import case_data, save_json

from bayespelvis.model.assembly import default_model
from bayespelvis.model.cases import get_case
from bayespelvis.model.paper import PAPER_PARAMETERS_18
from bayespelvis.plots.update import plot_bias, plot_mac_cases
from bayespelvis.update.evaluation import compare_to_truth
from bayespelvis.update.search import global_search

#: Section 5.3 / Fig. 10: the ranges the paper reports for version A.
PAPER_RANGES = {
    "frequency_percent": (-3.0, 35.0),
    "damping_percent": (-100.0, 400.0),
    "c_s_percent_fc_positive": (300.0, 500.0),
    "other_parameters_percent": (-30.0, 30.0),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/update")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument(
        "--max-nfev", type=int, default=800, help="budget of each local fit (version A converges slowly)"
    )
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = default_model()
    rec: dict = {"seed": args.seed, "paper_ranges": PAPER_RANGES}
    for version in ("A", "B"):
        comps = {}
        rows = {}
        for c in range(1, 8):
            truth = get_case(c).theta(model)
            r = global_search(
                model,
                case_data(model, c, args.seed),
                version,
                n_starts=args.starts,
                max_nfev=args.max_nfev,
                rng=np.random.default_rng(c),
            )
            cmp = compare_to_truth(model, r.theta, truth)
            comps[c] = cmp
            pe = 100 * cmp.parameter_error
            idx_cs = [model.parameters.index("c_s_L"), model.parameters.index("c_s_R")]
            other = [i for i in range(18) if i not in idx_cs]
            rows[c] = {
                "cost": r.cost,
                "noise_floor": r.noise_floor,
                "optima_costs": [o.cost for o in r.optima],
                "converged": r.success,
                "local_fits": r.n_local_fits,
                "wall_time_s": r.wall_time,
                "parameter_error_percent": dict(zip(model.parameters.names, pe.tolist(), strict=True)),
                "frequency_error_percent": (100 * cmp.frequency_error).tolist(),
                "damping_error_percent": (100 * cmp.damping_error).tolist(),
                "c_s_error_percent": pe[idx_cs].tolist(),
                "other_parameter_range_percent": [float(pe[other].min()), float(pe[other].max())],
                "mac_diagonal": cmp.mac_diagonal.tolist(),
                "switched_modes": list(cmp.switched),
                "updated_frequency_hz": cmp.updated_modes.frequency_hz.tolist(),
            }
            fe, de = 100 * cmp.frequency_error, 100 * cmp.damping_error
            print(
                f"{version} case {c}: J={r.cost:.3e} freq err {fe.min():+.1f}..{fe.max():+.1f} %, "
                f"damping err {de.min():+.0f}..{de.max():+.0f} %, "
                f"c_s {pe[idx_cs].round(0).tolist()} %, others {pe[other].min():+.0f}..{pe[other].max():+.0f} %, "
                f"switched {cmp.switched}, {r.wall_time:.0f}s",
                flush=True,
            )
        names = PAPER_PARAMETERS_18 if version == "A" else model.parameters.names
        fig = plot_bias(
            comps, names, title=f"Version {version}: errors of the updated model (Eq. 8 noise, seed {args.seed})"
        )
        fig.savefig(out / f"fig10_version_{version.lower()}.png", dpi=120)
        fig = plot_mac_cases(comps, title=f"Version {version}: MAC true vs updated shapes at the 28 outputs")
        fig.savefig(out / f"fig11_mac_version_{version.lower()}.png", dpi=110)
        allf = np.concatenate([np.array(v["frequency_error_percent"]) for v in rows.values()])
        alld = np.concatenate([np.array(v["damping_error_percent"]) for v in rows.values()])
        rec[version] = {
            "cases": rows,
            "frequency_error_range_percent": [float(allf.min()), float(allf.max())],
            "damping_error_range_percent": [float(alld.min()), float(alld.max())],
        }
        print(f"{version}: frequency errors {allf.min():+.1f}..{allf.max():+.1f} %, ", end="")
        print(f"damping {alld.min():+.0f}..{alld.max():+.0f} %")
    save_json(out / "update_version_a_bias.json", rec)
    print(f"wrote figures and JSON to {out}/")


if __name__ == "__main__":
    main()
