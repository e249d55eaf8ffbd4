"""The run as a DataTree/netCDF, its report, and the sample/report commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from bayespelvis.bayes.modal_posterior import modal_posterior
from bayespelvis.bayes.results import add_modal_posterior, to_datatree
from bayespelvis.bayes.runs import load_run
from bayespelvis.bayes.sampler import SamplerSettings, sample_posterior
from bayespelvis.cli.main import main
from bayespelvis.errors import DataError, ParameterError
from bayespelvis.io.netcdf import save_datatree

FAST = SamplerSettings(n_walkers=40, n_ensembles=2, chunk=50, min_steps=100, max_steps=100, seed=5)


@pytest.fixture(scope="module")
def short_run(posterior7, map7):
    return sample_posterior(posterior7, map7, FAST)


def test_datatree_round_trip(tmp_path, short_run, posterior7, case7_updating):
    _, theta = case7_updating
    dt = to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=20, meta={"case": 7, "truth": theta})
    modal = modal_posterior(posterior7.likelihood.model, short_run.flat()[:10], theta, n_draws=None)
    dt = add_modal_posterior(dt, modal)
    for group in (
        "posterior",
        "sample_stats",
        "log_likelihood",
        "observed_data",
        "posterior_predictive",
        "modal_posterior",
    ):
        assert group in dt.children
    path = save_datatree(dt, tmp_path / "run.nc")
    run = load_run(path)
    assert run.names == posterior7.names
    assert_allclose(run.draws, short_run.draws, rtol=0, atol=0)  # few draws: stored without further thinning
    assert_allclose(run.observed, posterior7.likelihood.observed)
    assert run.predictive.shape == (20, 28, 56)
    assert_allclose(run.truth, theta)
    assert run.meta["case"] == 7 and run.attrs["noise_model"] == "gaussian"
    assert run.modal is not None and run.modal.frequency_hz.shape == (10, 18)
    assert_allclose(run.modal.reference.frequency_hz, modal.reference.frequency_hz)
    # pointwise log-likelihood adds up to the log-likelihood of each draw
    draw = run.draws[0, 0]
    assert_allclose(run.log_likelihood[0, 0].sum(), posterior7.likelihood(draw), rtol=1e-9)


def test_loo_runs_on_the_stored_run(tmp_path, short_run, posterior7):
    import arviz_stats
    import xarray as xr

    path = save_datatree(
        to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=10), tmp_path / "r.nc"
    )
    with xr.open_datatree(path, engine="h5netcdf") as dt:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # Pareto k warnings on a 100-step run
            res = arviz_stats.loo(dt)
    assert np.isfinite(res.elpd) and 0 < res.p < 60


def test_report_writes_every_figure(tmp_path, short_run, posterior7, case7_updating):
    from bayespelvis.plots.report import write_report

    _, theta = case7_updating
    dt = to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=20, meta={"truth": theta})
    modal = modal_posterior(posterior7.likelihood.model, short_run.flat()[:8], theta, n_draws=None)
    run = load_run(save_datatree(add_modal_posterior(dt, modal), tmp_path / "run.nc"))
    from bayespelvis.bayes.fine_grid import fine_grid_bands

    fine = fine_grid_bands(posterior7.likelihood.model, run, ["drive", "sacrum.p1.y"], n_draws=5)
    assert fine.bands.shape == (3, 2, 11001) and np.all(fine.bands[0] <= fine.bands[2])
    index = write_report(run, tmp_path / "report", modal=run.modal, outputs=["drive", "sacrum.p1.y"], fine_grid=fine)
    for name in ("corner.png", "trace.png", "rank.png", "ppc.png", "modal.png", "fine_grid.png", "index.md"):
        assert (tmp_path / "report" / name).stat().st_size > 0
    text = index.read_text()
    assert "NOT converged" in text and "truths lie outside" in text
    assert "z = (truth - posterior mean) / posterior SD" in text and "squared Mahalanobis distance d^2 = " in text
    md = (tmp_path / "report" / "index.md").read_text()
    assert "| parameter | unit | mean | SD | 99.7 % interval | truth | z |" in md
    assert "| m_ili_L | kg | " in md and "| f_k | 1 | " in md
    assert "| mode | frequency (Hz) | SD (Hz) | 95 % interval (Hz) | posterior mean (Hz) |" in md  # no truth_full


@pytest.mark.parametrize(
    ("value", "sd", "text"),
    [
        (123596.16, 334.2, "123600"),
        (0.53411984, 8.2e-5, "0.534120"),
        (13171.715, 3.57, "13171.7"),
        (0.99882472, 0.00168, "0.9988"),
        (1.2345678e-7, 1.1e-9, "1.235e-07"),
        (2.5e7, 3.1e4, "2.5000e+07"),
        (5.0, 0.0, "5"),
    ],
)
def test_values_are_written_with_the_digits_their_sd_supports(value, sd, text):
    from bayespelvis.plots.report import format_with_sd

    assert format_with_sd(value, sd) == text


def test_modal_plot_draws_the_tools_errors_beside_the_posterior_spread(short_run, posterior7, case7_updating):
    from bayespelvis.plots.bayes import plot_modal_posterior

    _, theta = case7_updating
    modal = modal_posterior(posterior7.likelihood.model, short_run.flat()[:8], theta, n_draws=None)
    errors = {"per-mode tool": np.linspace(0.1, 5.0, 18), "paper tools (max)": np.array([13.0])}
    fig = plot_modal_posterior(modal, table4_percent=np.full(18, 1.0), tool_errors_percent=errors)
    labels = fig.axes[1].get_legend_handles_labels()[1]
    assert "per-mode tool |damping error|" in labels and "paper tools (max) max |damping error|" in labels
    (line,) = [ln for ln in fig.axes[1].get_lines() if ln.get_label() == "per-mode tool |damping error|"]
    assert_allclose(line.get_ydata(), errors["per-mode tool"])
    with pytest.raises(ParameterError, match=r"tool_errors_percent\['bad'\] has 3 values, expected 18"):
        plot_modal_posterior(modal, tool_errors_percent={"bad": [1.0, 2.0, 3.0]})


def test_a_run_file_with_nan_draws_is_refused(tmp_path, short_run, posterior7):
    """A damaged run file whose draws decode to NaN is refused, not reported (the fuzz pass' garbled netCDF)."""
    import xarray as xr

    path = save_datatree(
        to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=4), tmp_path / "r.nc"
    )
    dt = xr.open_datatree(path, engine="h5netcdf").load()
    post = dt["posterior"].dataset
    name = next(iter(post.data_vars))
    values = post[name].values.copy()
    values.flat[5] = np.nan
    dt["posterior"] = xr.DataTree(post.assign({name: (post[name].dims, values)}))
    dt.to_netcdf(tmp_path / "nan.nc", engine="h5netcdf")
    with pytest.raises(DataError, match=r"run file .*nan\.nc': its draws are not all finite"):
        load_run(tmp_path / "nan.nc")
    assert np.all(np.isfinite(load_run(path).draws))  # the file it was copied from is read


@pytest.mark.parametrize("value", ["[1,2", '["a"]', "[[1.0]]", "[NaN]"], ids=["cut", "word", "nested", "nan"])
def test_a_run_file_with_damaged_held_values_is_refused(tmp_path, short_run, posterior7, value):
    import xarray as xr

    path = save_datatree(
        to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=4), tmp_path / "r.nc"
    )
    dt = xr.open_datatree(path, engine="h5netcdf").load()
    dt.attrs["fixed_theta"] = value
    dt.to_netcdf(tmp_path / "held.nc", engine="h5netcdf")
    with pytest.raises(DataError, match=r"held\.nc': its held values fixed_theta .* are not finite numbers"):
        load_run(tmp_path / "held.nc")
    del dt.attrs["fixed_theta"]
    dt.attrs["noise_g"] = -1.0
    dt.to_netcdf(tmp_path / "g.nc", engine="h5netcdf")
    with pytest.raises(DataError, match=r"g\.nc': its noise amplitude noise_g \(-1\.0\) is not a positive number"):
        load_run(tmp_path / "g.nc")


@pytest.mark.filterwarnings("ignore")  # arviz and numpy on draws without spread
def test_a_run_whose_draws_do_not_vary_is_reported_with_notes_not_an_error(tmp_path, short_run, posterior7):
    """Walkers that never moved: corner refuses the draws and their covariance is singular; the report says so."""
    import xarray as xr

    from bayespelvis.plots.report import write_report

    path = save_datatree(
        to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=4), tmp_path / "r.nc"
    )
    dt = xr.open_datatree(path, engine="h5netcdf").load()
    post = dt["posterior"].dataset.copy()
    for name in post.data_vars:
        post[name] = (post[name].dims, np.full_like(post[name].values, post[name].values.flat[0]))
    dt["posterior"] = xr.DataTree(post)
    dt.to_netcdf(tmp_path / "still.nc", engine="h5netcdf")
    run = load_run(tmp_path / "still.nc")
    page = write_report(run, tmp_path / "rep", outputs=[run.outputs[0]]).read_text()
    assert "Corner plot not drawn" in page and not (tmp_path / "rep" / "corner.png").exists()
    if run.truth is not None:
        assert "covariance is singular" in page


def test_load_run_rejects_other_files(tmp_path):
    f = tmp_path / "x.nc"
    f.write_text("not netcdf")
    with pytest.raises(DataError, match=r"is not a netCDF DataTree"):
        load_run(f)
    with pytest.raises(DataError, match=r"does not exist"):
        load_run(tmp_path / "none.nc")


def test_sample_command_json(tmp_path, capsys):
    import re

    out = tmp_path / "run.h5"
    code = main(
        [
            "sample",
            "--case",
            "7",
            "--grid",
            "screening",
            "--walkers",
            "40",
            "--chunk",
            "50",
            "--max-steps",
            "100",
            "--modal-draws",
            "5",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    obj = json.loads(capsys.readouterr().out)
    assert set(obj["parameters"]["m_sac"]) >= {"mean", "sd", "q0.0015", "q0.9985", "r_hat", "ess_bulk", "ess_tail"}
    assert len(obj["modes"]) == 18 and set(obj["modes"][0]) == {"frequency_hz", "damping_ratio"}
    assert obj["converged"] is False
    assert (tmp_path / "run.nc").exists()
    code = main(["report", str(tmp_path / "run.nc"), "--out", str(tmp_path / "rep")])
    assert code == 0 and (tmp_path / "rep" / "index.html").exists()
    assert (tmp_path / "rep" / "fine_grid.png").exists()  # the run's model file found from its record
    capsys.readouterr()
    (tmp_path / "bad.json").write_text('{"truth": {"m_sac": 1.0}}')
    for extra, message in [
        (
            ["--model", "pelvis-sensors.toml"],
            r"--model 'pelvis-sensors\.toml' is model 'pelvis-sensors'; the run is of",
        ),
        (["--truth", str(tmp_path / "bad.json")], r"--truth .* not a truth file with every parameter of the run"),
        (["--truth", str(tmp_path / "none.json")], r"--truth .* does not exist"),
        (["--outputs", "nose"], r"--outputs 'nose': not outputs of the run"),
    ]:
        code = main(["report", str(tmp_path / "run.nc"), "--out", str(tmp_path / "rep2"), *extra])
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "rep2").exists()  # refused before any figure


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sample"], r"give either a data file or --case N"),
        (["sample", "x.uff", "--case", "7"], r"give either a data file or --case N"),
        (["sample", "--case", "7", "--out", "run.nc"], r"the checkpoint must end in \.h5"),
        (["sample", "/no/data.uff"], r"UFF file '/no/data\.uff' does not exist"),
        (["sample", "--case", "7", "--walkers", "10"], r"--walkers 10: must be at least twice the 20 free parameters"),
        (["sample", "--case", "7", "--ensembles", "1"], r"--ensembles 1: must lie in \[2, 16\]"),
        (["report", "/no/run.nc", "--out", "r"], r"run file '/no/run\.nc' does not exist"),
    ],
)
def test_sample_and_report_bad_arguments(tmp_path, capsys, monkeypatch, argv, message):
    import re

    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(message, err), err


def test_a_run_stored_without_pointwise_terms_loads_and_stays_small(tmp_path, short_run, posterior7):
    """pointwise=False leaves out the log_likelihood group; the report's loader takes the run, LOO says why not."""
    from bayespelvis.bayes.compare import compare_versions

    rng = np.random.default_rng(0)
    full = save_datatree(to_datatree(short_run, posterior7, rng, n_predictive=20), tmp_path / "full.nc")
    dt = to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=20, pointwise=False)
    assert "log_likelihood" not in dt.children and dt.attrs["pointwise_log_likelihood"] == 0
    small = save_datatree(dt, tmp_path / "small.nc")
    assert small.stat().st_size < full.stat().st_size
    run = load_run(small)
    assert run.log_likelihood is None and run.predictive.shape == (20, 28, 56)
    with pytest.raises(DataError, match=r"without its pointwise log-likelihood cannot enter PSIS-LOO"):
        compare_versions(dt, dt)


def test_the_predictive_draws_fit_their_size_budget(short_run, posterior7):
    """28 outputs x 56 lines x 16 bytes = 25 kB per draw: a 0.1 MB budget keeps the floor of 20 draws, 1 MB 41."""
    tiny = to_datatree(short_run, posterior7, np.random.default_rng(0), predictive_mb=0.1)
    assert tiny.attrs["n_predictive"] == 20
    some = to_datatree(short_run, posterior7, np.random.default_rng(0), predictive_mb=1.0)
    assert some.attrs["n_predictive"] == 2**20 // (16 * 28 * 56)
    assert some["posterior_predictive"]["frf_re"].shape == (1, 41, 28, 56)


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "own-folder"])
def test_a_report_that_fails_leaves_no_folder_it_made(tmp_path, short_run, posterior7, monkeypatch, capsys, existing):
    """A report that fails half-way removes the folder it made (an empty --out was a fuzz finding), not an older one."""
    import bayespelvis.plots.report as report_module
    from bayespelvis.io.files import output_folder

    path = save_datatree(
        to_datatree(short_run, posterior7, np.random.default_rng(0), n_predictive=4), tmp_path / "r.nc"
    )
    out = tmp_path / "rep"
    if existing:
        output_folder(out)

    def failing(run, folder, **kwargs):
        output_folder(folder)
        (folder / "half.png").write_bytes(b"")
        raise DataError("the figure failed")

    monkeypatch.setattr(report_module, "write_report", failing)
    assert main(["report", str(path), "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == "bayespelvis report: error: the figure failed"
    assert out.exists() == existing
