"""vibsync-plot figures: PNG size, and the plotted lines are the input traces (Line2D data)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib.image  # noqa: E402

from vibsync_ros import figures, plot_cli, sim_cli  # noqa: E402
from vibsync_ros.model import analysis  # noqa: E402
from vibsync_ros.model.parameters import load_preset  # noqa: E402

WIDTH, HEIGHT = figures.FIGURE_SIZE


@pytest.fixture(scope="module")
def run_csv(tmp_path_factory) -> Path:
    """1 s of the Fig. 7 scenario written by vibsync-sim (start-up from rest, 100 rows)."""
    path = tmp_path_factory.mktemp("runs") / "fig7_start.csv"
    assert sim_cli.main(["fig7", "--duration", "1", "--csv", str(path), "--quiet"]) == 0
    return path


def csv_columns(path: Path) -> dict[str, np.ndarray]:
    """The CSV read independently of figures.read_run."""
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {name: np.array([float(row[name]) for row in rows]) for name in ("t", "omega1", "alpha", "x_c", "y_c")}


def png_shape(path: Path) -> tuple[int, int]:
    height, width = matplotlib.image.imread(path).shape[:2]
    return width, height


def test_sync_map_lines_are_sgn_g(tmp_path):
    presets = {name: load_preset(name) for name in ("table1_5a_7b_7d", "table1_5b_7c")}
    figure = figures.sync_map_figure(presets)
    for ax, parameters in zip(figure.axes, presets.values()):
        (line,) = ax.lines[:1]
        omega, sign = line.get_xdata(), line.get_ydata()
        np.testing.assert_array_equal(sign, np.sign(analysis.synchronization_function(parameters, omega)))
        dotted = [l.get_xdata()[0] for l in ax.lines[1:]]
        np.testing.assert_allclose(dotted, analysis.transition_speeds(parameters, omega[-1]))
    row_5b = figure.axes[1].lines[0]
    # Fig. 5b (README table): undesired at 27-99 and 128-138 rad/s, desired elsewhere (157 rad/s: desired)
    at = dict(zip(np.round(row_5b.get_xdata()), row_5b.get_ydata()))
    assert [at[w] for w in (20.0, 50.0, 115.0, 133.0, 157.0)] == [1, -1, 1, -1, 1]
    assert png_shape(figures.save_png(figure, tmp_path / "map.png")) == (WIDTH, HEIGHT)


def test_ramp_lines_are_the_run_traces(run_csv, tmp_path):
    parameters = load_preset("table1_5b_7c")
    expected = csv_columns(run_csv)
    figure = figures.ramp_figure(figures.read_run(run_csv), parameters)
    for ax, column, scale in zip(figure.axes, ("omega1", "alpha", "x_c", "y_c"), (1.0, 1.0, 1e3, 1e3)):
        (line,) = ax.lines
        np.testing.assert_array_equal(line.get_xdata(), expected["t"])
        np.testing.assert_array_equal(line.get_ydata(), scale * expected[column])
    assert np.ptp(expected["omega1"]) > 10.0 and np.ptp(expected["y_c"]) > 1e-5   # a start-up, not zeros
    assert png_shape(figures.save_png(figure, tmp_path / "ramp.png")) == (WIDTH, HEIGHT)


def test_undesired_bands_lie_where_sgn_g_is_negative():
    """A speed ramp 0 -> 160 rad/s over 160 s for row 5b/7c: bands at 27-99 and 128-138 rad/s."""
    parameters = load_preset("table1_5b_7c")
    t = np.linspace(0.0, 160.0, 16001)
    bands = figures.undesired_intervals(parameters, t, omega=t.copy())
    speeds = analysis.transition_speeds(parameters, 160.0)          # 26.95, 99.13, 128.10, 137.71
    np.testing.assert_allclose(np.ravel(bands), speeds, atol=0.011)
    figure = figures.ramp_figure({"t": t, "omega1": t, "omega2": t, "alpha": 0 * t, "x_c": 0 * t, "y_c": 0 * t},
                                 parameters)
    for ax in figure.axes:
        spans = [patch.get_x() for patch in ax.patches]
        # the drawn bands follow the 0.5 s running mean of the speed: 0.25 s late on a 1 rad/s^2 ramp
        assert len(spans) == 2 and spans == pytest.approx([b[0] + 0.25 for b in bands], abs=0.02)


def test_running_mean():
    t = np.arange(10.0)
    np.testing.assert_allclose(figures.running_mean(t, t, 2.0), [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8])


def test_staircase_lines_are_alpha_per_run(run_csv, tmp_path):
    runs = [(label, figures.read_run(run_csv)) for label in "AB"]
    expected = csv_columns(run_csv)
    figure = figures.staircase_figure(runs)
    alpha_axes = [ax for ax in figure.axes if ax.get_ylabel().endswith("α [rad]")]
    assert [ax.get_ylabel().split("\n")[0] for ax in alpha_axes] == ["A", "B"]
    for ax in alpha_axes:
        np.testing.assert_array_equal(ax.lines[0].get_xdata(), expected["t"])
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), expected["alpha"])
    assert png_shape(figures.save_png(figure, tmp_path / "stairs.png")) == (WIDTH, HEIGHT)


def test_cli_writes_each_figure(run_csv, tmp_path):
    for argv in (["map", "--presets", "table1_5b_7c"], ["ramp", str(run_csv)],
                 ["staircase", str(run_csv), str(run_csv), "--labels", "A", "B"]):
        out = tmp_path / f"{argv[0]}.png"
        assert plot_cli.main([*argv, "-o", str(out)]) == 0
        assert png_shape(out) == (WIDTH, HEIGHT)


@pytest.mark.parametrize("argv, message", [
    (["map", "--presets", "no_such_preset"], "unknown preset 'no_such_preset'"),
    (["staircase", "RUN", "--labels", "A", "B"], "--labels: 2 given for 1 CSV files"),
    (["ramp", "RUN", "--preset", "table1_5b_7c"], "missing column(s) alpha"),
])
def test_cli_bad_input_exits_2_naming_it(argv, message, tmp_path, capsys):
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("t,omega1,omega2,x_c,y_c\n0,0,0,0,0\n")
    argv = [str(bad_csv) if a == "RUN" else a for a in argv]
    assert plot_cli.main([*argv, "-o", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err


def test_cli_output_folder_must_exist(tmp_path, capsys):
    assert plot_cli.main(["map", "-o", str(tmp_path / "no" / "x.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_read_run_needs_the_columns(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty file"):
        figures.read_run(empty)
