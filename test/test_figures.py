"""vibsync-plot figures: PNG size, and the plotted lines are the input traces (Line2D data)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib.image  # noqa: E402

from vibsync_ros import figures, plot_cli, sim_cli  # noqa: E402
from vibsync_ros.display import phase_in_view  # noqa: E402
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
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    return {name: np.array([float(row[name]) for row in rows])
            for name in ("t", "omega1", "alpha", "x_c", "y_c", "setpoint")}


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
        dotted = [line.get_xdata()[0] for line in ax.lines[1:]]
        np.testing.assert_allclose(dotted, analysis.transition_speeds(parameters, omega[-1]))
    row_5b = figure.axes[1].lines[0]
    # Fig. 5b (docs/reproduction.md table): undesired at 27-99 and 128-138 rad/s, desired elsewhere (157 rad/s: desired)
    at = dict(zip(np.round(row_5b.get_xdata()), row_5b.get_ydata()))
    assert [at[w] for w in (20.0, 50.0, 115.0, 133.0, 157.0)] == [1, -1, 1, -1, 1]
    assert png_shape(figures.save_png(figure, tmp_path / "map.png")) == (WIDTH, HEIGHT)


def label_boxes(figure, ax) -> list:
    renderer = figure.canvas.get_renderer()
    return [text.get_window_extent(renderer) for text in ax.texts]


def test_sync_map_transition_labels_do_not_overlap():
    """Row 5a's 58.1 and 63.7 rad/s were drawn on top of each other; no label may touch another,
    the +1 line or the title, and each names its transition speed."""
    for names in (("table1_5a_7b_7d", "table1_5b_7c"), ("table1_4", "table1_7a_7e")):
        check_transition_labels({name: load_preset(name) for name in names})


def check_transition_labels(presets):
    figure = figures.sync_map_figure(presets)
    figure.canvas.draw()
    for ax, parameters in zip(figure.axes, presets.values()):
        speeds = analysis.transition_speeds(parameters, parameters.omega_base * 1.05)
        assert sorted(float(t.get_text()) for t in ax.texts) == pytest.approx(sorted(speeds), abs=0.05)
        boxes = label_boxes(figure, ax)
        for i, a in enumerate(boxes):
            assert not any(a.overlaps(b) for b in boxes[i + 1:]), ax.get_title()
            plus_one = ax.transData.transform((0.0, 1.0))[1]
            assert a.y0 > plus_one and a.y1 < ax.get_window_extent().y1    # above the +1 line, inside the axes


def drawn_phase(ax):
    """The phase line of a ramp or staircase panel: x, y with the gaps (NaN) left out."""
    x, y = ax.lines[0].get_xdata(), ax.lines[0].get_ydata()
    keep = ~np.isnan(y)
    return x, y, keep


def test_phase_is_drawn_in_minus_half_pi_to_three_half_pi_without_jumps():
    """The desired state alpha = pi jitters across the wrap of (-pi, pi] (a 'broken square wave' before), the
    undesired alpha = 0 across that of [0, 2 pi) (two traces, at 0 and 2 pi); drawn in [-pi/2, 3 pi/2) each is
    one line, and a slip leaves a gap instead of a vertical line."""
    t = np.linspace(0.0, 10.0, 1001)
    settle = np.pi * np.clip(5.0 - t, 0.0, 0.5) / 0.5                   # pi until 4.5 s, 0 from 5 s (a switch)
    alpha = settle + 0.01 * np.sin(40 * t) + np.where(t > 8.0, 2.5 * (t - 8.0), 0.0)   # ... then a slip
    run = {"t": t, "alpha": np.remainder(alpha + np.pi, 2 * np.pi) - np.pi}       # as vibsync-sim writes it
    figure = figures.staircase_figure([("A", run)])
    x, y, keep = drawn_phase(figure.axes[0])
    np.testing.assert_array_equal(x[keep], t)
    np.testing.assert_allclose(y[keep], np.mod(run["alpha"] + np.pi / 2, 2 * np.pi) - np.pi / 2)
    segments = np.split(y, np.flatnonzero(np.isnan(y)))
    assert max(np.max(np.abs(np.diff(s[~np.isnan(s)])), initial=0.0) for s in segments) < 0.2   # no jump drawn
    assert np.all((y[keep] >= -np.pi / 2) & (y[keep] < 1.5 * np.pi))
    assert np.isnan(y[x <= 8.0]).sum() == 0         # neither alpha = pi nor alpha = 0 (from 5 s) wraps
    assert np.isnan(y[x > 8.0]).sum() >= 1          # the slip crosses the wrap at 3 pi/2


def test_ramp_lines_are_the_run_traces(run_csv, tmp_path):
    parameters = load_preset("table1_5b_7c")
    expected = csv_columns(run_csv)
    figure = figures.ramp_figure(figures.read_run(run_csv), parameters)
    for ax, column, scale in zip([figure.axes[i] for i in (0, 2, 3)], ("omega1", "x_c", "y_c"), (1.0, 1e3, 1e3)):
        line = ax.lines[0]
        np.testing.assert_array_equal(line.get_xdata(), expected["t"])
        np.testing.assert_array_equal(line.get_ydata(), scale * expected[column])
    x, y, keep = drawn_phase(figure.axes[1])
    np.testing.assert_array_equal(x[keep], expected["t"])
    np.testing.assert_array_equal(y[keep], phase_in_view(expected["alpha"]))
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
        x, y, keep = drawn_phase(ax)
        np.testing.assert_array_equal(x[keep], expected["t"])
        np.testing.assert_array_equal(y[keep], phase_in_view(expected["alpha"]))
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


def test_ramp_draws_the_setpoint_and_explains_the_shading(run_csv):
    expected = csv_columns(run_csv)
    figure = figures.ramp_figure(figures.read_run(run_csv), load_preset("table1_5b_7c"))
    setpoint = figure.axes[0].lines[1]
    np.testing.assert_array_equal(setpoint.get_ydata(), expected["setpoint"])
    labels = [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
    assert labels == ["undesired α = 0 predicted (sgn G < 0)", "ω1", "setpoint ω_s"]


def test_staircase_marks_the_loss_of_synchronism_and_draws_m_sync_max():
    t = np.linspace(0.0, 10.0, 101)
    slips = np.where(t >= 6.0, 1, 0) + np.where(t >= 8.0, 1, 0)
    run = {"t": t, "alpha": np.pi + 0 * t, "delta_m_load": 0.5 * t, "m_sync_max": 3.0 + 0 * t, "slip_count": slips}
    figure = figures.staircase_figure([("A", run)])
    alpha_axis, load_axis = figure.axes
    assert [line.get_xdata()[0] for line in alpha_axis.lines if line.get_linestyle() == "-."] == [6.0]
    assert [text.get_text() for text in alpha_axis.texts] == ["lost at 6.0 s at ΔM = 3 N m"]
    np.testing.assert_array_equal(load_axis.lines[1].get_ydata(), run["m_sync_max"])
    assert figures.loss_of_synchronism({**run, "slip_count": 0 * slips}) is None


def test_the_csv_names_its_run_and_vibsync_plot_uses_it(run_csv, tmp_path, capsys):
    provenance = figures.read_provenance(run_csv)
    assert provenance["scenario"] == "fig7" and provenance["preset"] == "table1_5b_7c"
    assert provenance["source"].endswith("fig7.yaml") and provenance["parameter_file"] is None
    out = tmp_path / "ramp.png"
    assert plot_cli.main(["ramp", str(run_csv), "-o", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err
    assert plot_cli.main(["ramp", str(run_csv), "--preset", "table1_5a_7b_7d", "-o", str(out)]) == 0
    assert ("was run with scenario fig7, preset table1_5b_7c; the bands are those of --preset table1_5a_7b_7d"
            in capsys.readouterr().err)
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(line for line in run_csv.open() if not line.startswith("#")))
    assert plot_cli.main(["ramp", str(bare), "-o", str(out)]) == 0
    assert "does not say its parameters; the bands are those of the default preset" in capsys.readouterr().err


def test_map_presets_has_help(capsys):
    with pytest.raises(SystemExit):
        plot_cli.main(["map", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--presets P [P ...] shipped presets, one panel each" in help_text and "table1_4" in help_text
