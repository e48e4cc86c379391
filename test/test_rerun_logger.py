"""The Rerun live view: a short run recorded to .rrd and read back with the rerun SDK.

The recording must hold the simulated values (time series and 3D scene), the events and the
blueprint; the sinks must never block on a missing or silent viewer.
"""
from __future__ import annotations

import dataclasses
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vibsync_ros import live_view_text as text
from vibsync_ros import rerun_logger as rl
from vibsync_ros.display import phase_in_view
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation, wrap_angle
from vibsync_ros.testing import wait_until

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

POINT_P = (0.1, 0.5, 0.05)
N_SAMPLES = 400
REPO = Path(__file__).resolve().parents[1]


@dataclass
class FakeStatus:
    """The estimator.SyncStatus fields the logger reads."""

    state: str
    alpha: float
    slip_count: int
    m_sync_max: float
    margin: float
    omega: float
    delta_m_load: float
    phase_lag: float
    predicted_state: str = "desired"
    c_factor: float = 0.5
    machine_class: str = "conveyor"
    nearest_transition: float = math.nan


def fake_status(k: int, sample) -> FakeStatus:
    """State changes at sample 150, a slip at sample 300; the load rises by 1 mN m per sample."""
    delta_m = -1e-3 * k
    m_sync_max = 0.5 + 1e-3 * k
    return FakeStatus(state="starting" if k < 150 else "desired", alpha=sample.alpha,
                      slip_count=0 if k < 300 else 1, m_sync_max=m_sync_max, margin=m_sync_max - abs(delta_m),
                      omega=float(np.mean(sample.omega)), delta_m_load=delta_m,
                      phase_lag=wrap_angle(sample.alpha - math.pi))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Samples of a start-up with a spun-up rotor pair, and the .rrd the logger wrote of them."""
    parameters = load_preset("table1_5b_7c")
    simulation = ConveyorSimulation(parameters, point_p=POINT_P)
    simulation.y[14:16] = (100.0, 100.0)      # rotor speeds: let the body move within 0.4 s
    simulation.y[7] = 2.0                     # phi2 [rad]: alpha != 0
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    logger = rl.RerunLogger.open(f"save:{path}", parameters, simulation.point_p)
    samples, statuses = [], []
    for k in range(N_SAMPLES):
        simulation.step(1)
        sample = simulation.sample()
        status = fake_status(k, sample)
        logger.log(sample, status)
        samples.append(sample)
        statuses.append(status)
    logger.event("rejected input: speed_setpoint = -1 rad/s", level="warn")
    logger.close()
    return parameters, samples, statuses, path


def temporal_rows(path: Path, entity: str, component: str) -> tuple[np.ndarray, list]:
    """(sim_time [ns], values) of one component of one entity, in time order."""
    reader = RrdReader(path)
    times, values = [], []
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component in batch.schema.names and rl.TIMELINE in batch.schema.names:
            times += batch.column(rl.TIMELINE).cast("int64").to_pylist()
            values += batch.column(component).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [values[i] for i in order]


def nanoseconds(t) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def test_recording_has_the_entity_paths(run):
    _, _, _, path = run
    reader = RrdReader(path)
    entities = {chunk.entity_path for chunk in reader.stream(store=reader.recordings()[0]).to_chunks()}
    expected = {"/" + p for p in [*rl.SAMPLE_PLOTS, *rl.STATUS_PLOTS, *rl.AMPLITUDE_PLOTS]} | {
        "/scene", "/scene/trough", "/scene/trough/body", "/scene/trough/rotors/axes", "/scene/trough/rotors/masses",
        "/scene/trough/rotors/cranks", "/scene/trough/force", "/scene/trough/labels", "/scene/trail", "/events",
        "/events_recent", "/status"}
    assert expected <= entities


def test_time_series_equal_the_simulated_values(run):
    _, samples, _, path = run
    t = nanoseconds([s.t for s in samples])
    expected = {
        "/plots/speed": [[s.omega[0], s.omega[1], s.setpoint, s.omega_s] for s in samples],
        "/plots/phase/alpha": [[phase_in_view(s.alpha)] for s in samples],
        "/plots/phase/desired": [[math.pi] for s in samples],
        "/plots/phase/undesired": [[0.0] for s in samples],
        "/plots/raw/xy": [[1e3 * s.body[0], 1e3 * s.body[1]] for s in samples],       # [mm]
        "/plots/raw/psi": [[1e3 * s.body[3]] for s in samples],                        # [mrad]
        "/plots/torque": [[s.m_el[0], s.m_el[1]] for s in samples],
    }
    for entity, values in expected.items():
        times, logged = temporal_rows(path, entity, "Scalars:scalars")
        np.testing.assert_array_equal(times, t, err_msg=entity)
        np.testing.assert_array_equal(np.array(logged), np.array(values), err_msg=entity)
    # the run really moved: the comparison is not one of zeros
    assert np.ptp([s.body[1] for s in samples]) > 1e-5
    assert np.ptp([s.omega[0] for s in samples]) > 1.0


def test_status_series_equal_the_estimator_values(run):
    _, samples, statuses, path = run
    times, logged = temporal_rows(path, "/plots/sync", "Scalars:scalars")
    np.testing.assert_array_equal(times, nanoseconds([s.t for s in samples]))
    np.testing.assert_array_equal(np.array(logged), [[abs(s.delta_m_load), s.m_sync_max] for s in statuses])


def test_alpha_is_drawn_in_minus_half_pi_to_three_half_pi_so_neither_locked_state_wraps():
    """alpha just either side of pi (the desired state) and of 0 (the undesired) stays next to it."""
    assert phase_in_view(math.pi) == pytest.approx(math.pi)
    assert phase_in_view(-math.pi + 1e-3) == pytest.approx(math.pi + 1e-3)
    assert phase_in_view(math.pi - 1e-3) == pytest.approx(math.pi - 1e-3)
    assert phase_in_view(0.0) == 0.0 and phase_in_view(-1e-3) == pytest.approx(-1e-3)
    assert phase_in_view(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)          # a slip wraps between them


def test_alpha_is_coloured_by_the_state(run):
    _, samples, statuses, path = run
    _, colors = temporal_rows(path, "/plots/phase/alpha", "SeriesPoints:colors")
    expected = [rl.STATE_COLORS[status.state] for status in statuses]
    assert [rgba(c[0])[:3] for c in colors] == expected
    _, outline = temporal_rows(path, "/scene/trough/body", "Boxes3D:colors")
    assert rgba(outline[-1][0])[:3] == rl.STATE_COLORS["desired"]


def rgba(packed: int) -> tuple:
    return tuple((int(packed) >> shift) & 0xFF for shift in (24, 16, 8, 0))


def sinusoids(amplitudes, omega, rate, seconds, offset=0.0):
    """Samples of q_k = offset + A_k cos(phi1 + phase_k) with phi1 = omega t, at ``rate``."""
    t = np.arange(round(seconds * rate)) / rate
    phi1 = omega * t
    phases = np.array([0.3, -1.2, 2.0])[:len(amplitudes)]
    values = offset + np.asarray(amplitudes) * np.cos(phi1[:, None] + phases)
    return t, phi1, values


@pytest.mark.parametrize("rate", [100.0, 1000.0, 137.0])
def test_revolution_amplitudes_are_the_first_harmonic(rate):
    """25 Hz at 100 samples/s (the node's rate, 4 per revolution; the raw trace aliases), 1000 and 137 Hz."""
    amplitudes = [0.7, 2.0, 1.4]
    t, phi1, values = sinusoids(amplitudes, 157.08, rate, 2.0, offset=0.05)
    estimator = rl.RevolutionAmplitudes()
    times, found = [], []
    for chunk in np.array_split(np.arange(len(t)), 7):            # batches split revolutions anywhere
        end_times, amplitude = estimator.add(t[chunk], phi1[chunk], values[chunk])
        times += list(end_times)
        found += list(amplitude)
    revolutions = 2.0 * 157.08 / (2 * math.pi)                      # 50
    assert len(times) >= revolutions / 2 - 1 and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(found, np.tile(amplitudes, (len(found), 1)), rtol=1e-9)


def test_revolution_amplitudes_at_rest_close_windows_on_time():
    estimator = rl.RevolutionAmplitudes(max_window=0.5)
    t = np.arange(200) * 0.01
    times, amplitude = estimator.add(t, np.zeros_like(t), np.full((200, 3), 1e-15))
    assert len(times) == 3 and np.all(amplitude < 1e-14)           # 0.5 s windows, nothing but noise


def test_events_log_state_change_slip_and_rejected_input(run):
    _, samples, _, path = run
    times, texts = temporal_rows(path, "/events", "TextLog:text")
    _, levels = temporal_rows(path, "/events", "TextLog:level")
    texts, levels = [x[0] for x in texts], [x[0] for x in levels]
    speed_150, speed_300 = np.mean(samples[150].omega), np.mean(samples[300].omega)
    assert texts[0] == (f"starting → desired at {speed_150:.1f} rad/s; ΔM -0.15 N m, "
                        "M_sync,max 0.65 N m") and levels[0] == "INFO"
    assert times[0] == nanoseconds(samples[150].t)
    assert texts[1] == (f"slip 1 at {speed_300:.1f} rad/s: ΔM -0.30 N m against M_sync,max 0.80 N m"
                        ) and levels[1] == "WARN"
    assert times[1] == nanoseconds(samples[300].t)
    assert texts[2] == "rejected input: speed_setpoint = -1 rad/s" and levels[2] == "WARN"
    assert times[2] == nanoseconds(samples[-1].t)
    assert len(texts) == 3


def scene_frames(samples, rate: float = 30.0) -> list:
    """Indices of the samples the logger draws: the first in each 1/rate s slot of model time."""
    slots = [math.floor(sample.t * rate + 1e-9) for sample in samples]
    return [k for k, slot in enumerate(slots) if k == 0 or slot > slots[k - 1]]


def test_trough_pose_is_the_scaled_body_motion(run):
    _, samples, _, path = run
    frames = scene_frames(samples)
    assert len(frames) == 13                                   # 0.001-0.4 s: slots 0 to 12 at 30 Hz
    times, translations = temporal_rows(path, "/scene/trough", "Transform3D:translation")
    _, quaternions = temporal_rows(path, "/scene/trough", "Transform3D:quaternion")
    np.testing.assert_array_equal(times, nanoseconds([samples[k].t for k in frames]))
    body = np.array([samples[k].body for k in frames])
    np.testing.assert_allclose(np.array(translations)[:, 0], 50.0 * body[:, :3], rtol=1e-6, atol=1e-9)
    # rotate a body vector with the logged quaternion: r + (phi, theta, Psi) x r to first order
    r = np.array([0.3, -0.2, 0.1])
    for q, b in zip(np.array(quaternions)[:, 0], body):
        rotation = 10.0 * b[[5, 4, 3]]
        np.testing.assert_allclose(rotate(q, r), r + np.cross(rotation, r), atol=2 * np.linalg.norm(rotation) ** 2)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by the unit quaternion q = (x, y, z, w)."""
    u, w = q[:3], q[3]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_eccentric_masses_at_their_angles(run):
    parameters, samples, _, path = run
    c = parameters.conveyor
    frames = scene_frames(samples)
    _, positions = temporal_rows(path, "/scene/trough/rotors/masses", "Points3D:positions")
    radius = 4.0 * c.e
    for k, drawn in zip(frames, positions):
        phi1, phi2 = samples[k].phi
        expected = [[c.zeta10 + radius * math.cos(phi1), c.xi10 + radius * math.sin(phi1), c.eta10],
                    [-c.zeta10 + radius * math.cos(phi2), c.xi10 - radius * math.sin(phi2), c.eta10]]
        np.testing.assert_allclose(drawn, expected, rtol=1e-6, atol=1e-6)


def test_exciting_force_and_trail(run):
    parameters, samples, _, path = run
    c = parameters.conveyor
    frames = scene_frames(samples)
    _, vectors = temporal_rows(path, "/scene/trough/force", "Arrows3D:vectors")
    phi = np.array([samples[k].phi for k in frames])
    omega = np.array([samples[k].omega for k in frames])
    np.testing.assert_allclose(np.array(vectors)[:, 0], 1e-4 * rl.exciting_force(phi, omega, c.m_w * c.e),
                               rtol=1e-6, atol=1e-6)
    _, strips = temporal_rows(path, "/scene/trail", "LineStrips3D:strips")
    p = np.array(POINT_P)
    options = rl.SceneOptions()
    for k, strip in zip(frames, strips):
        t_frame, now = samples[k].t, samples[k].point_position
        in_trail = np.array([s.point_position for s in samples if t_frame - options.trail_duration <= s.t <= t_frame])
        drawn = np.array(strip[0])[-len(in_trail):]                    # a shorter trail repeats its first point
        reach = 50.0 * np.max(np.linalg.norm(in_trail - now, axis=1))
        scale = 50.0 * min(1.0, options.trail_reach / reach) if reach > 0 else 50.0
        np.testing.assert_allclose(drawn, p + 50.0 * (now - p) + scale * (in_trail - now), rtol=1e-5, atol=1e-6)
        assert np.max(np.linalg.norm(drawn - drawn[-1], axis=1)) <= options.trail_reach + 1e-6   # it stays near P


def test_exciting_force_directions():
    """alpha = pi: the forces add along y (conveying); alpha = 0: along x (docs/model.md)."""
    phi1 = np.array([0.3, 1.2])
    omega = np.full((2, 2), 150.0)
    unbalance = 4.0 * 0.021
    along_y = rl.exciting_force(np.column_stack([phi1, phi1 + math.pi]), omega, unbalance)
    np.testing.assert_allclose(along_y[:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(along_y[:, 1], 2 * unbalance * 150.0 ** 2 * np.sin(phi1))
    along_x = rl.exciting_force(np.column_stack([phi1, phi1]), omega, unbalance)
    np.testing.assert_allclose(along_x[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(along_x[:, 0], 2 * unbalance * 150.0 ** 2 * np.cos(phi1))


def test_blueprint_is_sent_with_the_recording(run):
    """Every plot is a view; only alpha's y range is fixed (PHASE_RANGE), the others follow the data shown."""
    reader = RrdReader(run[3])
    (blueprint,) = reader.blueprints()
    views, ranges = {}, {}
    for chunk in reader.stream(store=blueprint).to_chunks():
        batch = chunk.to_record_batch()
        view = "/".join(str(chunk.entity_path).split("/")[:3])
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origin = batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]
            views[view] = (origin, batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0])
        if "ScalarAxis:range" in batch.schema.names and batch.column("ScalarAxis:range").to_pylist()[0]:
            ranges[view] = tuple(batch.column("ScalarAxis:range").to_pylist()[0][0])
    plots = ["plots/speed", "plots/phase", "plots/sync", "plots/torque",
             *[f"plots/{kind}/{q}" for kind in ("amplitude", "raw") for q in ("xy", "psi")]]
    assert sorted(views.values()) == sorted([("scene", "3D"), ("status", "TextDocument"), ("events", "TextLog"),
                                             ("events_recent", "TextDocument"),
                                             *[(p, "TimeSeries") for p in plots]])
    drawn = {views[view][0]: axis for view, axis in ranges.items()}
    assert drawn == {"plots/phase": pytest.approx(rl.PHASE_RANGE)}
    assert rl.PHASE_RANGE[0] < -math.pi / 2 and rl.PHASE_RANGE[1] > 1.5 * math.pi     # no trace on a border


def test_status_panel_says_state_speeds_load_and_margin(run):
    _, samples, statuses, path = run
    times, texts = temporal_rows(path, "/status", "TextDocument:text")
    assert len(texts) >= 1 and times[-1] == nanoseconds(samples[-1].t)
    last, status = texts[-1][0], statuses[-1]
    assert last.startswith("**DESIRED**: α = π: the forces add along the trough\n\npredicted at this speed: "
                           "**desired**, next change at — · t = 0.4 s")
    for number in (f"{samples[-1].omega[0]:.1f} rad/s | {samples[-1].omega[1]:.1f} rad/s", "-0.40 N m",
                   f"{status.m_sync_max:.2f} N m", f"{status.margin:+.2f} N m",
                   f"{math.degrees(status.phase_lag):+.1f} °", "| 1 |", "No fault active.",
                   "c = M_sync,max / M_n = 0.50 at this speed: meets the conveyor class (Table 2: sifters at least "
                   "1.5, feeders at least 1, conveyors at least 0.5)"):
        assert number in last


PANEL = text.PanelValues(t=95.0, segment=1, omega1=153.1, omega2=159.6, setpoint=157.1, state="unsynchronized",
                         predicted_state="desired", phase_lag=1.2, delta_m_load=0.7, m_sync_max=0.59, margin=-0.11,
                         slip_count=6, c_factor=0.59, machine_class="conveyor", nearest_transition=35.6)


def test_the_panel_shows_margin_and_lag_only_in_the_desired_state_and_faults_with_their_margin():
    unsynchronized = text.status_markdown(PANEL)
    assert "| 153.1 rad/s | 159.6 rad/s | 157.1 rad/s | +0.70 N m | 0.59 N m | — | — | 6 |" in unsynchronized
    with_hz = text.status_markdown(dataclasses.replace(PANEL, pole_pairs=2, setpoint=50.0))
    assert "| 50.0 rad/s (15.9 Hz) |" in with_hz                            # Hz typed as rad/s shows
    assert "(margin and δ: only while the desired state is held)" in unsynchronized
    trip = dict(faults=("motor_supply[2] = false",), maintenance_margin=1.19, static_maintenance_margin=1.57)
    tripped = text.status_markdown(dataclasses.replace(PANEL, state="desired", segment=2, **trip))
    assert "**FAULT: motor_supply[2] = false** · maintenance margin +1.19 N m by look-ahead (static +1.57 N m): " \
           "the tripped rotor is kept in step through the trough" in tripped
    assert "+0.11" not in tripped and "segment 2 (after a reset)" in tripped and "-0.11" not in unsynchronized
    pending = text.status_markdown(dataclasses.replace(PANEL, state="desired",
                                                       **trip | {"maintenance_margin": math.nan}))
    assert "· maintenance margin: look-ahead pending (static +1.57 N m)" in pending
    slipping = text.status_markdown(dataclasses.replace(PANEL, **trip))     # unsynchronized: no margin, no "kept"
    assert "the tripped rotor is out of step: the trough does not keep it" in slipping
    assert "+1.19" not in slipping and "+1.57" not in slipping and "kept in step" not in slipping
    assert text.fault_text((), math.nan) == "faults cleared: both motors supplied, no fault active"
    assert text.fault_text(("motor_supply[2] = false",), -0.3, 0.4).endswith(
        "maintenance margin -0.30 N m by look-ahead (static +0.40 N m): the tripped rotor runs down")


def test_every_text_has_only_glyphs_the_viewer_draws():
    """A glyph missing from the viewer's font makes Rerun 0.41's viewer panic (seen: U+2716)."""
    texts = [text.status_markdown(dataclasses.replace(PANEL, state=state, faults=faults, maintenance_margin=1.0))
             for state in ("starting", "desired", "undesired", "unsynchronized")
             for faults in ((), ("motor_supply[2] = false", "bearing_loss[1] = 0.05"))]
    texts += [text.state_change_text("desired", "unsynchronized", 150.0, 0.5, 0.6), text.slip_text(1, 9, 1, 2, 3),
              text.fault_text(("motor_supply[2] = false",), 1.0), text.fault_text((), 0.0),
              text.recent_markdown([(1.0, 1, "WARN", "x"), (2.0, 2, "INFO", "y")])]
    texts += [label for plots in (rl.SAMPLE_PLOTS, rl.STATUS_PLOTS, rl.AMPLITUDE_PLOTS)
              for plot in plots.values() for label, _ in plot.lines]
    assert set("".join(texts)) <= text.VIEWER_CHARACTERS, set("".join(texts)) - text.VIEWER_CHARACTERS


def test_the_recent_events_panel_holds_no_event_after_its_time(run):
    _, samples, _, path = run
    event_times, _ = temporal_rows(path, "/events", "TextLog:text")
    times, documents = temporal_rows(path, "/events_recent", "TextDocument:text")
    assert len(documents) == len(event_times) == 3
    for time_ns, (document,) in zip(times, documents):
        listed = [float(line.split("`")[1].split()[0]) for line in document.splitlines()]
        assert listed == sorted(listed, reverse=True)                      # newest first
        assert max(listed) * 1e9 <= time_ns + 1 and len(listed) == int(np.sum(event_times <= time_ns))


@pytest.mark.parametrize("sink, parsed", [
    ("off", ("off", None)), ("auto", ("auto", None)), ("spawn", ("spawn", None)),
    ("connect", ("connect", rl.DEFAULT_CONNECT_URL)),
    ("connect:rerun+http://10.0.0.2:9877/proxy", ("connect", "rerun+http://10.0.0.2:9877/proxy")),
    ("save:/tmp/a.rrd", ("save", "/tmp/a.rrd")), ("serve", ("serve", None)), ("serve:9900", ("serve", "9900"))])
def test_parse_sink(sink, parsed):
    assert rl.parse_sink(sink) == parsed


@pytest.mark.parametrize("sink", ["", "on", "save:", "save:run.csv", "serve:port", "spawn:now", None])
def test_bad_sink_names_the_allowed_forms(sink):
    with pytest.raises(ValueError, match="allowed off, auto, spawn"):
        rl.parse_sink(sink)


@pytest.fixture
def parameters():
    return load_preset("table1_5b_7c")


def test_off_and_headless_auto_give_no_logger(parameters, monkeypatch, caplog):
    assert rl.RerunLogger.open("off", parameters, POINT_P) is None
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert rl.RerunLogger.open("auto", parameters, POINT_P) is None
    assert rl.RerunLogger.open("spawn", parameters, POINT_P) is None
    assert "cannot spawn a viewer (no DISPLAY/WAYLAND_DISPLAY)" in caplog.text


def test_missing_rerun_sdk_gives_no_logger(parameters, monkeypatch, caplog, tmp_path):
    monkeypatch.setitem(sys.modules, "rerun", None)          # import rerun -> ImportError
    assert rl.RerunLogger.open(f"save:{tmp_path / 'x.rrd'}", parameters, POINT_P) is None
    assert "rerun-sdk is not installed" in caplog.text


def test_save_into_a_missing_folder_gives_no_logger(parameters, tmp_path, caplog):
    assert rl.RerunLogger.open(f"save:{tmp_path / 'no' / 'x.rrd'}", parameters, POINT_P) is None
    assert "does not exist" in caplog.text


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_connect_without_a_viewer_returns_at_once(parameters, caplog):
    """rerun's connect_grpc would wait 5 s for a missing viewer; the TCP probe answers first."""
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    start = time.monotonic()
    assert rl.RerunLogger.open(f"connect:{url}", parameters, POINT_P) is None
    assert time.monotonic() - start < 2.0
    assert "no viewer listens" in caplog.text


SILENT_VIEWER = """
import socket, sys
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.rerun_logger import RerunLogger
server = socket.socket(); server.bind(("127.0.0.1", 0)); server.listen(4)
simulation = ConveyorSimulation(load_preset("table1_5b_7c"))
logger = RerunLogger.open(f"connect:rerun+http://127.0.0.1:{server.getsockname()[1]}/proxy",
                          simulation.parameters, simulation.point_p)
assert logger is not None
for _ in range(300):
    simulation.step(1)
    logger.log(simulation.sample(), None)
logger.close()
print("closed", flush=True)
"""


@pytest.mark.slow
def test_a_silent_viewer_does_not_hold_the_process(tmp_path):
    """A peer that accepts TCP but never answers gRPC: without the bound, rerun's at-exit flush
    waits for it without end; with it, close() returns and the process exits."""
    result = subprocess.run([sys.executable, "-c", SILENT_VIEWER], cwd=REPO, capture_output=True, text=True,
                            timeout=60, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    assert "closed" in result.stdout


def test_event_level_is_checked(run, tmp_path, parameters):
    logger = rl.RerunLogger.open(f"save:{tmp_path / 'e.rrd'}", parameters, POINT_P)
    with pytest.raises(ValueError, match="allowed debug, info, warn"):
        logger.event("x", level="loud")
    logger.close()
    logger.close()                                            # idempotent
    logger.event("after close is ignored")


def test_scene_options_are_checked(parameters, tmp_path):
    with pytest.raises(ValueError, match="displacement_scale = -1"):
        rl.RerunLogger.open(f"save:{tmp_path / 'o.rrd'}", parameters, POINT_P, displacement_scale=-1)


class StuckRecording:
    """A recording stream whose sends never return (a sink that hangs), counting what it got."""

    def __init__(self):
        self.release = __import__("threading").Event()
        self.sends = 0

    def log(self, *args, **kwargs):
        pass

    def send_columns(self, *args, **kwargs):
        self.sends += 1
        self.release.wait()

    def flush(self, timeout_sec=None):
        pass

    def disconnect(self):
        pass


@pytest.mark.slow
def test_a_hanging_sink_never_blocks_log_or_close(parameters, caplog, monkeypatch):
    monkeypatch.setattr(rl, "MAX_PENDING", 5)
    stuck = StuckRecording()
    logger = rl.RerunLogger(stuck, rr, parameters, POINT_P, rl.SceneOptions(batch_period=0.01), "stuck",
                            lossless=False)  # a viewer sink
    simulation = ConveyorSimulation(parameters)
    start = time.monotonic()
    for _ in range(200):                                      # 20 batches: 1 in the sender, 5 queued, rest dropped
        simulation.step(1)
        logger.log(simulation.sample(), None)
    logger.event("still responsive")
    logger.close()
    assert time.monotonic() - start < 10.0                    # rather than never
    assert stuck.sends == 1
    assert "does not keep up; dropping batches" in caplog.text
    stuck.release.set()


class CollectingRecording(StuckRecording):
    """A recording stream that keeps the sim_time index of every send_columns call."""

    def __init__(self):
        super().__init__()
        self.release.set()
        self.sent = []

    def send_columns(self, path, indexes, columns):
        self.sent.append((path, np.asarray(indexes[0].times).astype(np.int64)))

    def set_time(self, *args, **kwargs):
        pass


def test_a_reset_starts_the_plots_and_trail_afresh(parameters):
    """Time going back (the node's reset service) closes the batch: no entity gets a sample out of order."""
    recording = CollectingRecording()
    logger = rl.RerunLogger(recording, rr, parameters, POINT_P, rl.SceneOptions(), "collect", lossless=True)
    for _ in range(2):
        simulation = ConveyorSimulation(parameters)
        simulation.y[14:16] = (150.0, 150.0)
        for _ in range(70):
            simulation.step(10)
            logger.log(simulation.sample(), None)
    logger.close()
    sent = [(path, times) for path, times in recording.sent if len(times)]
    assert {"plots/speed", "plots/amplitude/xy", "scene/trail"} <= {path for path, _ in sent}
    for path, times in sent:
        assert np.all(np.diff(times.astype(np.int64)) > 0), path
    speed = [times.astype(np.int64) for path, times in sent if path == "plots/speed"]
    assert len(speed) == 4                                           # 0.7 s twice: two batches each
    # the second segment starts SEGMENT_GAP after the first ends, on the same timeline: kept apart
    assert speed[2][0] == pytest.approx(speed[1][-1] + 1e9 * (rl.SEGMENT_GAP + 0.01), abs=2)
    events = [times[0] for path, times in sent if path == "events"]
    assert events == [pytest.approx(speed[2][0] - 1e7, abs=2)]      # the reset's event, at the segment's start


def test_scene_rate_holds_at_a_coarse_sample_rate():
    """At 100 samples/s the 3D frames still come at 30 per second (not 25), over blocks split anywhere."""
    times, last_slot, drawn = np.arange(1, 1201) * 0.01, -math.inf, 0
    for block in np.array_split(times, 17):
        frames, last_slot = rl.frame_indices(block, 30.0, last_slot)
        drawn += len(frames)
    assert drawn == 361                                 # the slots of 0.01 ... 12.00 s: 0 to 360


@pytest.fixture
def grpc_server():
    """A rerun gRPC server without a viewer window (``rerun --serve-grpc``), as a viewer stand-in."""
    executable = rl.viewer_executable()
    if executable is None:
        pytest.skip("no rerun executable")
    port = free_port()
    server = subprocess.Popen([executable, "--serve-grpc", "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    wait_until(lambda: rl.viewer_listening(url), 20.0, f"the rerun server at {url}", poll=0.1)
    yield server, url
    try:
        os.killpg(server.pid, signal.SIGKILL)  # the `rerun` script and the viewer binary it starts
    except ProcessLookupError:                 # a test already made the viewer go away
        pass
    server.wait()


def test_connect_to_a_viewer_delivers_and_closes_cleanly(grpc_server, parameters, caplog):
    _, url = grpc_server
    logger = rl.RerunLogger.open(f"connect:{url}", parameters, POINT_P)
    assert logger is not None and logger.description == f"viewer at {url}"
    simulation = ConveyorSimulation(parameters)
    for _ in range(300):
        simulation.step(1)
        logger.log(simulation.sample(), None)
    assert logger.flush()
    logger.close()
    assert "dropped" not in caplog.text and "Flush timed out" not in caplog.text


VANISHING_VIEWER = """
import subprocess, sys, time
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation
from vibsync_ros.rerun_logger import RerunLogger
simulation = ConveyorSimulation(load_preset("table1_5b_7c"))
logger = RerunLogger.open(sys.argv[1], simulation.parameters, simulation.point_p)
assert logger is not None
for _ in range(200):
    simulation.step(1)
    logger.log(simulation.sample(), None)
logger.flush()
subprocess.run(["kill", "-KILL", "--", "-" + sys.argv[2]])   # the viewer (its whole process group) goes away
time.sleep(0.5)
for _ in range(600):
    simulation.step(1)
    logger.log(simulation.sample(), None)
logger.close()
print("closed", flush=True)
"""


@pytest.mark.slow
def test_a_viewer_that_goes_away_does_not_hold_the_process(grpc_server):
    server, url = grpc_server
    result = subprocess.run([sys.executable, "-c", VANISHING_VIEWER, f"connect:{url}", str(server.pid)], cwd=REPO,
                            capture_output=True, text=True, timeout=60,
                            env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    assert "closed" in result.stdout


class FakeRerun:
    """Stands in for the rerun module in ``_spawn``: records the call, or fails like a viewer that cannot start."""

    def __init__(self, error: Exception | None = None):
        self.error, self.calls = error, []

    def spawn(self, **kwargs):
        self.calls.append(kwargs)
        if self.error is not None:
            raise self.error


def test_spawn_uses_the_found_viewer_and_survives_its_failure(monkeypatch, caplog):
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rl, "viewer_executable", lambda: "/opt/bin/rerun")
    working = FakeRerun()
    assert rl._spawn(working, "REC", "BLUEPRINT") == "spawned viewer (/opt/bin/rerun)"
    assert working.calls == [dict(executable_path="/opt/bin/rerun", recording="REC", default_blueprint="BLUEPRINT")]
    assert rl._spawn(FakeRerun(RuntimeError("winit: no display")), "REC", "BLUEPRINT") is None
    assert "spawning the viewer failed (winit: no display)" in caplog.text
    monkeypatch.setattr(rl, "viewer_executable", lambda: None)
    assert rl._spawn(working, "REC", "BLUEPRINT") is None
    assert "no 'rerun' executable" in caplog.text


def test_auto_needs_a_display_and_the_viewer(monkeypatch):
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    monkeypatch.setattr(rl, "viewer_executable", lambda: None)
    assert rl.RerunLogger.open("auto", load_preset("table1_5b_7c"), POINT_P) is None


def test_a_recording_keeps_every_sample_of_a_fast_run(parameters, tmp_path, monkeypatch):
    """save: a producer far faster than the writer (vibsync-sim) waits for it instead of dropping batches."""
    monkeypatch.setattr(rl, "MAX_PENDING", 2)
    path = tmp_path / "fast.rrd"
    logger = rl.RerunLogger.open(f"save:{path}", parameters, POINT_P, batch_period=0.01)
    simulation = ConveyorSimulation(parameters)
    times = []
    for _ in range(3000):                                     # 300 batches through a queue of 2
        simulation.step(1)
        logger.log(simulation.sample(), None)
        times.append(simulation.t)
    logger.close()
    logged, _ = temporal_rows(path, "/plots/speed", "Scalars:scalars")
    assert np.array_equal(np.unique(logged), nanoseconds(times))


def test_vibsync_sim_records_its_rows_with_the_fault_in_status_and_events(tmp_path):
    """vibsync-sim --rerun hands the compiled path's rows to the logger: the recording holds the CSV's
    values, the fault as an event with its maintenance margin, and a Status panel that names it."""
    import csv
    import json

    from vibsync_ros import sim_cli

    path, out_csv, out_json = tmp_path / "trip.rrd", tmp_path / "trip.csv", tmp_path / "trip.json"
    assert sim_cli.main(["motor_trip", "--duration", "22", "--rerun", str(path), "--csv", str(out_csv),
                         "--json", str(out_json), "--quiet"]) == 0
    margin = json.loads(out_json.read_text())["faults"][0]["prediction"]["margin"]
    with out_csv.open() as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    times, speeds = temporal_rows(path, "/plots/speed", "Scalars:scalars")
    np.testing.assert_array_equal(times, nanoseconds([float(r["t"]) for r in rows]))
    np.testing.assert_allclose(np.array(speeds), [[float(r[c]) for c in ("omega1", "omega2", "setpoint", "omega_s")]
                                                  for r in rows], rtol=1e-9)
    event_times, events = temporal_rows(path, "/events", "TextLog:text")
    fault = [(t, e[0]) for t, e in zip(event_times, events) if e[0].startswith("fault:")]
    assert len(fault) == 1 and fault[0][0] == nanoseconds(20.0)
    assert f"motor_supply[2] = false · maintenance margin {margin:+.2f} N m by look-ahead" in fault[0][1] and margin > 0
    panel_times, panels = temporal_rows(path, "/status", "TextDocument:text")
    assert np.all(np.diff(panel_times) <= nanoseconds(0.5) + 1)                 # every half second of the run
    after = [p[0] for t, p in zip(panel_times, panels) if t > nanoseconds(20.0)]
    before = [p[0] for t, p in zip(panel_times, panels) if t < nanoseconds(20.0)]
    assert after and all("**FAULT: motor_supply[2] = false**" in p for p in after)
    assert all("No fault active." in p for p in before) and "**DESIRED**" in after[-1]
