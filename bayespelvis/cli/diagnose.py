"""``bayespelvis diagnose``: where a recording and its model disagree, which physics is missing, and the fit with it.

``bayespelvis diagnose data.uff [--model FILE] [--json] [--out DIR]`` fits the
model's default version to the recording (at most 600 of its lines, every
k-th), tests whether anything is missing (omnibus misfit and score tests of
every candidate of the library, false-alarm rate 1 %, calibrated by a
parametric bootstrap of Eq. 8 noise), maps the misfit over channel x band,
refits the leading candidates and names the one the evidence supports if it
explains the misfit (``missing_physics``: a candidate, ``none`` or
``unexplained``). The noise amplitude is the file's ``g`` or, when it has none,
the model-free estimate from the output combinations no structure can excite.
A mobility or accelerance recording is converted to receptance (divided by
``j omega`` once or twice; a 0 Hz line is dropped). ``--out DIR`` writes the
report (``index.html``: maps before and after, candidate table, added
parameters, modal table) and the result as ``diagnosis.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bayespelvis.cli.common import add_model_option, model_from_args, print_json
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.io.files import check_output_path, check_report_folder, output_folder
from bayespelvis.io.uff import read_uff
from bayespelvis.model.assembly import PelvisModel

__all__ = ["TIME_BUDGET_S", "add_parser", "check_recording", "run"]

_EPILOG = """\
exit status: 0 when the diagnosis ran, whatever its verdict (read "missing_physics"); 2 for a bad argument, a
bad model file or a recording that does not fit the model (missing channels, channels the model does not have,
another structure's node numbers), with a one-line message on stderr; 130 when interrupted.
--json prints one JSON object on stdout and nothing else; progress goes to stderr.
"""

#: The default of ``--time-budget`` (DiagnoseSettings.time_budget_s; the API's default is none): 2 of the issue's
#: 10 minutes for a 28 x 11001-line file on 2 cores left to the steps that always run (docs/diagnose.md).
TIME_BUDGET_S = 480.0
#: Fewest lines a diagnosis needs (the tests' degrees of freedom, the map's bands).
MIN_LINES = 20
#: Most lines a diagnosis takes (a 28 x 20000-line Jacobian of 40 parameters is ~360 MB).
MAX_LINES = 20000


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg, unused-ignore]
    """Register ``diagnose`` and its options."""
    p = sub.add_parser(
        "diagnose",
        help="locate and name missing physics in a recording",
        description=__doc__,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("data", help="UFF 58 file with every output of the model (receptance, mobility or accelerance)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    p.add_argument("--out", metavar="DIR", help="folder for the report (index.html, figures) and diagnosis.json")
    p.add_argument(
        "--max-lines",
        type=int,
        default=600,
        metavar="N",
        help=f"lines used, every k-th of the file ({MIN_LINES}-{MAX_LINES}; default 600)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=1000,
        metavar="N",
        help="bootstrap draws of the null (200-100000; default 1000; the smallest p-value is 1/(N+1))",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and of the search (default 0)")
    p.add_argument("--no-identify", action="store_true", help="skip the identified-modes comparison (faster)")
    p.add_argument(
        "--time-budget",
        type=float,
        default=TIME_BUDGET_S,
        metavar="S",
        help="seconds after which no optional step starts (second search, mode hops, second chances; restarts and"
        " later rounds' refits not if they would end after it); the verdict's own steps always run, and what was"
        f" skipped is said (default {TIME_BUDGET_S:g}, which keeps a 28 x 11001-line file within 10 minutes on 2"
        " cores; 0: none of them; inf: no limit)",
    )
    p.add_argument(
        "--nested",
        action="store_true",
        help="weigh the final two refits and the baseline by nested sampling too, and decide by it (slower: about"
        " 3 minutes a model at 600 lines)",
    )
    shown = p.add_mutually_exclusive_group()
    shown.add_argument(
        "--progress",
        action="store_true",
        help="progress on stderr even when it is not a terminal (default: a bar on a terminal only)",
    )
    shown.add_argument("--quiet", action="store_true", help="no progress at all")
    add_model_option(p)
    p.set_defaults(run=run)


def _check(args: argparse.Namespace) -> None:
    if not MIN_LINES <= args.max_lines <= MAX_LINES:
        raise ParameterError(f"--max-lines {args.max_lines}: must lie in [{MIN_LINES}, {MAX_LINES}]")
    # the decision needs p < alpha = 0.01 from 2 min(p) with p >= 1/(N+1): N >= 200
    if not 200 <= args.bootstrap <= 100000:
        raise ParameterError(
            f"--bootstrap {args.bootstrap}: must lie in [200, 100000] (fewer draws cannot reach the 1 % false-alarm"
            " rate)"
        )
    if args.seed < 0:
        raise ParameterError(f"--seed {args.seed}: must be >= 0")
    if not args.time_budget >= 0:  # NaN too
        raise ParameterError(f"--time-budget {args.time_budget}: must be >= 0 seconds (inf: no limit)")
    if args.out is not None:  # refused before the run, not after it
        out = check_report_folder(args.out, "--out")
        if not out.is_dir():  # its parent must take it
            check_output_path(out, "--out")
        else:  # and the result file, a regular file or none
            check_output_path(out / "diagnosis.json", "--out")


def check_recording(model: PelvisModel, data: FRFData, source: str) -> FRFData:
    """The recording as receptances, checked against the model's channels (before any fit).

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        As read from the file.
    source : str
        The file, for the messages.

    Returns
    -------
    FRFData
        Receptances (mobility and accelerance divided by ``j omega`` once or twice; a 0 Hz line dropped).

    Raises
    ------
    DataError
        One line: no FRF of the recording is an output of the model (another structure, or another model
        file), some are not, outputs of the model are missing, a channel sits at another node than the
        model's (another structure's numbering), or too few lines remain.
    """
    from bayespelvis.cli.recording import check_recording as check_channels

    data = check_channels(model, data, source).data
    if data.frequency_hz.size < MIN_LINES:
        raise DataError(f"{source}: {data.frequency_hz.size} usable lines, a diagnosis needs at least {MIN_LINES}")
    band = model.spec.lines.band
    if band is not None:
        f = data.frequency_hz
        n_in = int(np.count_nonzero((f >= band[0]) & (f <= band[1])))
        if n_in < MIN_LINES:
            raise DataError(
                f"{source}: {n_in} of its lines lie in the model file's band {band[0]:g}-{band[1]:g} Hz ([model] "
                f"lines; the recording: {f[0]:g}-{f[-1]:g} Hz), a diagnosis needs at least {MIN_LINES}"
            )
    return data


class _Progress:
    """Progress on stderr: a tqdm bar on a terminal, else one line per step (never on stdout)."""

    def __init__(self, mode: str, n_steps: int) -> None:
        self.mode = mode
        self.t0 = time.monotonic()
        self.bar: Any = None
        self.started = False
        if mode == "bar":
            from tqdm import tqdm

            self.bar = tqdm(
                total=n_steps,
                file=sys.stderr,
                leave=False,
                dynamic_ncols=True,
                disable=False,  # the bar is made only for a terminal
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps [{elapsed}]",
            )

    def __call__(self, msg: str) -> None:
        if self.bar is not None:  # the previous step is done; the bar names the one that starts
            if self.started and self.bar.n < self.bar.total - 1:
                self.bar.update(1)
            self.started = True
            self.bar.set_description_str(msg[:70])
        elif self.mode == "lines":
            print(f"bayespelvis diagnose: [{time.monotonic() - self.t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _progress_mode(args: argparse.Namespace) -> str:
    if args.quiet:
        return "none"
    tty = sys.stderr.isatty()
    if tty:
        return "bar"
    return "lines" if args.progress else "none"


def run(args: argparse.Namespace) -> int:
    """Run ``bayespelvis diagnose`` (module docstring); returns the exit status."""
    from bayespelvis.workflows.diagnose import DiagnoseSettings, diagnose

    _check(args)
    model = model_from_args(args)
    raw = read_uff(args.data)
    data = check_recording(model, raw, str(args.data))
    settings = DiagnoseSettings(
        max_lines=args.max_lines,
        n_boot=args.bootstrap,
        seed=args.seed,
        identify=not args.no_identify,
        nested=args.nested,
        time_budget_s=None if np.isinf(args.time_budget) else args.time_budget,
    )
    # as the workflow says: the fit, the rounds (two messages each), the final map, identification, the report
    steps = 1 + 2 * settings.max_rounds + 1 + settings.identify + (args.out is not None)
    progress = _Progress(_progress_mode(args), steps)
    say: Callable[[str], None] = progress
    if raw.kind != "receptance":
        say(f"{raw.kind} recording converted to receptance ({data.frequency_hz.size} lines)")
    try:
        result = diagnose(model, data, settings, progress=say)
        record = result.to_json()
        if args.out is not None:
            from bayespelvis.io.files import write_text
            from bayespelvis.workflows.diagnose_report import write_diagnosis_report

            say("writing the report")
            out = Path(args.out)
            output_folder(out)
            write_text(out / "diagnosis.json", json.dumps(record, indent=1) + "\n", "diagnosis file")
            write_diagnosis_report(result, out)
    finally:
        progress.close()
    if args.json:
        print_json(record)
        return 0
    _print_summary(record, args.out)
    return 0


def _parameter_text(v: dict[str, Any]) -> str:
    """An added parameter of the JSON: MAP +- Laplace SD, or the MAP and its 99.7 % profile interval."""

    def g(x: float | None, fmt: str) -> str:
        return "n/a" if x is None else format(x, fmt)

    if v["interval_method"] == "profile":
        lo, hi = v["interval_99_7"]
        return f"{g(v['map'], '.6g')} (MAP), 99.7 % profile interval {g(lo, '.4g')} to {g(hi, '.4g')}"
    return f"{g(v['map'], '.6g')} +- {g(v['laplace_sd'], '.2g')}"


def _print_summary(record: dict[str, Any], out: str | None) -> None:
    m = record["mismatch"]
    print(
        f"mismatch {'DETECTED' if m['detected'] else 'not detected'} (p = {m['p_value']:.3g}, false-alarm rate "
        f"{record['alpha']:g}); missing physics: {record['missing_physics']}"
    )
    imp = record["improvement"]
    print(f"chi2/dof {imp['chi2_per_dof_before']:.4g} -> {imp['chi2_per_dof_after']:.4g}; noise g = "
          f"{record['noise_g']:.3e} {record['noise_g_unit']} ({record['noise_g_source']}); "
          f"{record['lines']} lines")  # fmt: skip
    print(f"{'candidate':>24} {'score p':>9} {'log B':>8}  where")
    for c in record["candidates"]:
        lb = "-" if c["log_bayes_factor_decision"] is None else f"{c['log_bayes_factor_decision']:.2f}"
        print(f"{c['name']:>24} {c['score_p_value']:9.3g} {lb:>8}  {c['where']}")
        for n, v in c["parameters"].items():
            print(f"{'':>26}{n} = {_parameter_text(v)}")
    if m["channels"]:
        print(f"channels: {', '.join(m['channels'][:10])}")
    if record["time_budget"]["skipped"]:
        tb = record["time_budget"]
        print(f"time budget of {tb['seconds']:g} s spent; not run: {', '.join(tb['skipped'])}")
    if record["baseline_at_prior_bound"]:
        print(f"the baseline fit sits on a bound of the prior of: {', '.join(record['baseline_at_prior_bound'])}")
    if out is not None:
        print(f"report: {Path(out) / 'index.html'}")
