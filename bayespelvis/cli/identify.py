"""``bayespelvis identify``: modal parameters from FRFs in a UFF 58 file (PolyMAX, RFP or pole/residue fit).

The estimators are model-free: ``identify`` takes no ``--model``. The table lists the selected modes only;
the poles left out (unstable, at a negative frequency, outside the band, duplicated, stable at too few
orders) follow it in their own list, and the other warnings go to stderr.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from bayespelvis.cli.common import check_count, figure_path, print_json
from bayespelvis.errors import ParameterError
from bayespelvis.identify.results import IdentifiedModes, ModeWarning, RejectedPole
from bayespelvis.io.files import save_figure

__all__ = ["METHODS", "REJECTION_KINDS", "add_parser", "format_rejected", "format_table", "mode_table", "run"]

METHODS = ("polymax", "rfp", "poleres")
#: Warnings about poles that are not in the table: printed in the list of poles left out, not as warnings.
REJECTION_KINDS = ("unstable", "duplicated", "moved")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    p = sub.add_parser("identify", help="identify modes from FRFs in a UFF 58 file", description=__doc__)
    p.add_argument("data", metavar="DATA.uff", help="UFF file with datasets 58 (FRFs of one reference)")
    p.add_argument("--method", choices=METHODS, default="polymax", help="estimator (default polymax)")
    p.add_argument("--band", type=float, nargs=2, metavar=("F_MIN", "F_MAX"), help="band in Hz (default: all lines)")
    p.add_argument("--order-max", type=int, default=60, help="highest model order (default 60)")
    p.add_argument("--order-min", type=int, default=2, help="lowest model order of the diagram (default 2)")
    p.add_argument(
        "--subbands",
        choices=("auto", "none"),
        default="auto",
        help="split the band into overlapping sub-bands of frequency ratio 4 (auto, default) or not",
    )
    p.add_argument(
        "--partner",
        choices=("conjugate", "free"),
        default="free",
        help="partner poles: free (default; any system, e.g. hysteretic damping) or conjugate (a real system); "
        "for polymax/rfp 'free' gives the LSFD step independent partner residues",
    )
    p.add_argument(
        "--add-modes",
        type=int,
        default=2,
        help="modes that may be added where the fit error exceeds the noise (default 2; 0: report only)",
    )
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="polymax/rfp: keep the poles of the stabilization diagram (no output-error refinement)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="write the stabilization diagram (with the CMIF)")
    p.set_defaults(run=run)


def mode_table(result: IdentifiedModes) -> list[dict[str, Any]]:
    """``modes`` list: SI units, damping ratios as fractions, shapes as real and imaginary parts."""
    out = []
    for k in range(result.n_modes):
        out.append(
            {
                "mode": k + 1,
                "frequency_hz": float(result.frequency_hz[k]),
                "damping_ratio": float(result.damping_ratio[k]),
                "std_frequency_hz": float(result.std_frequency_hz[k]),
                "std_damping_ratio": float(result.std_damping_ratio[k]),
                "pole_real": float(result.poles[k].real),
                "pole_imag": float(result.poles[k].imag),
                "mode_shape_re": result.shapes[:, k].real.tolist(),
                "mode_shape_im": result.shapes[:, k].imag.tolist(),
            }
        )
    return out


def format_table(result: IdentifiedModes, source: str) -> str:
    """Plain-text modal table (frequency Hz, damping %, standard deviations)."""
    lines = [
        f"{result.method}: {result.n_modes} modes from {source} ({result.kind}, {len(result.labels)} FRFs), "
        f"band {result.band_hz[0]:g}-{result.band_hz[1]:g} Hz",
        f"{'mode':>4} {'freq (Hz)':>12} {'sd (Hz)':>10} {'damping (%)':>12} {'sd (%)':>9}",
    ]
    for k in range(result.n_modes):
        lines.append(
            f"{k + 1:>4} {result.frequency_hz[k]:12.4f} {result.std_frequency_hz[k]:10.2e} "
            f"{100 * result.damping_ratio[k]:12.4f} {100 * result.std_damping_ratio[k]:9.2e}"
        )
    return "\n".join(lines)


def format_rejected(result: IdentifiedModes) -> str:
    """The poles left out of the table, one per line (empty when there are none).

    The poles the estimator fitted and removed (:attr:`IdentifiedModes.rejected`: frequency, damping,
    reason), then the poles the stabilization diagram did not select (warnings of :data:`REJECTION_KINDS`).
    """
    lines = []
    for r in result.rejected:
        lines.append(f"  {r.frequency_hz:12.4f} Hz  damping {100 * r.damping_ratio:9.4f} %  {r.reason}")
    for w in result.warnings:
        if ModeWarning.of(w).kind in REJECTION_KINDS:
            lines.append(f"  {w}")
    if not lines:
        return ""
    return "poles left out of the table:\n" + "\n".join(lines)


def _band(args: argparse.Namespace, f: np.ndarray) -> tuple[float, float] | None:
    """``--band`` within the data; a band reaching beyond the data is used as its part inside, with a warning."""
    if args.band is None:
        return None
    lo, hi = float(args.band[0]), float(args.band[1])
    if hi < f[0] or lo > f[-1]:
        raise ParameterError(f"--band {lo:g} {hi:g}: outside the data ({f[0]:g}-{f[-1]:g} Hz)")
    used = (max(lo, float(f[0])), min(hi, float(f[-1])))
    if used != (lo, hi):
        import warnings

        warnings.warn(
            f"--band {lo:g} {hi:g} Hz reaches beyond the data ({f[0]:g}-{f[-1]:g} Hz): band used {used[0]:g}-"
            f"{used[1]:g} Hz",
            UserWarning,
            stacklevel=2,
        )
    return used


def run(args: argparse.Namespace) -> int:
    from bayespelvis.identify import polymax, rfp
    from bayespelvis.identify.options import RationalOptions
    from bayespelvis.identify.poleres import poleres
    from bayespelvis.io.uff import read_uff

    check_count(args.order_max, "--order-max")
    if not 1 <= args.order_min <= args.order_max:
        raise ParameterError(f"--order-min {args.order_min}: must lie in 1..--order-max ({args.order_max})")
    check_count(args.add_modes, "--add-modes")
    if args.band is not None and not np.all(np.isfinite(args.band)):
        raise ParameterError(f"--band {args.band[0]:g} {args.band[1]:g}: frequencies must be finite")
    if args.band is not None and not args.band[0] < args.band[1]:
        raise ParameterError(f"--band {args.band[0]:g} {args.band[1]:g}: lower edge must be below upper edge")
    if args.band is not None and not args.band[0] >= 0:
        raise ParameterError(f"--band {args.band[0]:g} {args.band[1]:g}: frequencies must be >= 0 Hz")
    plot = figure_path(args.plot) if args.plot else None
    data = read_uff(args.data)
    band = _band(args, data.frequency_hz)
    opts = RationalOptions(
        order_max=args.order_max,
        order_min=args.order_min,
        subbands="auto" if args.subbands == "auto" else None,
        lsfd_partner="independent" if args.partner == "free" else "conjugate",
        refine=not args.no_refine,
        add_modes=args.add_modes,
    )
    if args.method == "polymax":
        result = polymax(data, band, opts)
    elif args.method == "rfp":
        result = rfp(data, band, opts)
    else:
        start = polymax(data, band, opts, uncertainty=False)
        result = poleres(data, start=start, band=band, partner=args.partner, add_modes=args.add_modes)
    if plot is not None:
        from bayespelvis.identify._input import prepare
        from bayespelvis.identify.indicators import cmif
        from bayespelvis.plots.identify import plot_stabilization

        b = prepare(data, band)
        split = result.diagram is not None and result.diagram.subbands_hz.shape[0] > 1
        fig = plot_stabilization(
            result, indicator=(b.frequency_hz, cmif(b)[0]), title=f"{args.method}: {args.data}", log_frequency=split
        )
        save_figure(fig, plot, dpi=120)
    if args.json:
        print_json(
            {
                "method": result.method,
                "source": str(args.data),
                "kind": result.kind,
                "band_hz": [float(x) for x in result.band_hz],
                "order_max": args.order_max,
                "labels": list(result.labels),
                "modes": mode_table(result),
                "rejected": [RejectedPole.as_dict(r) for r in result.rejected],
                "warnings": [str(w) for w in result.warnings],
                "warnings_detail": [ModeWarning.of(w).as_dict() for w in result.warnings],
            }
        )
    else:
        print(format_table(result, str(args.data)))
        rejected = format_rejected(result)
        if rejected:
            print(rejected)
        for w in result.warnings:
            if ModeWarning.of(w).kind not in REJECTION_KINDS:
                print(f"bayespelvis identify: warning: {w}", file=sys.stderr)
    return 0 if np.all(np.isfinite(result.frequency_hz)) else 1
