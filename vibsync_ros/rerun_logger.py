"""Live view of the running twin in Rerun (rerun-sdk 0.41): 3D scene, time series, event log (docs/live_view.md).

Contract: ``RerunLogger.open(sink, parameters, point_p)`` gives a logger, or None for the sink ``off``
(``parse_sink``: off, auto, spawn, connect[:URL], save:PATH.rrd, serve[:PORT]); then
``log(sample, status)`` per output sample, ``event(text, level)`` for rejected inputs and resets,
``close()`` at the end. ``log`` only appends to a list and never blocks the caller; a sender thread
sends every ``batch_period`` of simulated time as one ``send_columns`` call per entity, the 3D scene
decimated to ``scene_rate`` frames per simulated second. A missing or silent viewer never blocks:
``connect`` probes the TCP port first, a full queue drops batches (warned once), ``close()`` bounds
the final flush. One explicit ``rr.RecordingStream("vibsync_ros")`` per logger (never the global
``rr.log``); rerun is imported only inside ``open``, so the package runs without rerun-sdk.

``build_blueprint`` lays out the view, ``plot_ranges`` fixes every plot's range from the parameters.
Frame (parameters.py, docs/model.md): x transverse, y along the trough, z up along the rotor
axes; rotor 1 at (+zeta10, xi10, eta10), rotor 2 at (-zeta10, xi10, eta10); the eccentric
masses at (e cos phi1, +e sin phi1) and (e cos phi2, -e sin phi2) about their axes.
"""
from __future__ import annotations

import logging
import math
import os
import queue
import shutil
import socket
import sys
import threading
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from .model.parameters import ParameterError, Parameters

LOG = logging.getLogger(__name__)

APPLICATION_ID = "vibsync_ros"
TIMELINE = "sim_time"
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
SINK_FORMS = "off, auto, spawn, connect, connect:URL, save:PATH.rrd, serve, serve:PORT"
CONNECT_PROBE_TIMEOUT = 0.25   # [s] TCP probe of a viewer before connect_grpc
CLOSE_TIMEOUT = 1.0            # [s] bound on the final flush / disconnect of a gRPC sink
MAX_PENDING = 200              # batches and events waiting for the sender thread; more are dropped (viewer
                               # sinks) or waited for (save: a recording is complete)

TWO_PI = 2.0 * math.pi
MILLI = 1e3                    # m -> mm, rad -> mrad in the plots
BLUE, ORANGE, GREY, GREEN, RED = (31, 119, 180), (255, 127, 14), (127, 127, 127), (44, 160, 44), (214, 39, 40)
STEEL = (70, 110, 160)        # the trough's outline
LABEL_COLORS = [BLUE, (220, 105, 0), (90, 135, 190), (90, 135, 190)]   # contrast >= 3:1 on light and dark


@dataclass(frozen=True)
class Plot:
    """One time-series entity: its lines (legend label, RGB), drawn as lines or as points."""

    lines: tuple
    points: bool = False


# Time series: one entity per plot, one scalar per line. Their order is the order of the values
# in the rows that feed them (_sample_row, _status_row, RevolutionAmplitudes).
SAMPLE_PLOTS = {
    "plots/speed": Plot((("ω1", BLUE), ("ω2", ORANGE), ("setpoint", GREY), ("inverter ω_s", GREEN))),
    "plots/phase/alpha": Plot((("α", RED),), points=True),     # points: a slip wraps without a vertical line
    "plots/phase/desired": Plot((("π: desired", GREY),)),
    "plots/raw/x": Plot((("x_C", BLUE),)),
    "plots/raw/y": Plot((("y_C", ORANGE),)),
    "plots/raw/psi": Plot((("Ψ", GREEN),)),
    "plots/torque": Plot((("M_el1", BLUE), ("M_el2", ORANGE))),
}
STATUS_PLOTS = {
    "plots/sync": Plot((("|ΔM|", RED), ("M_sync,max", BLUE))),     # the margin is the gap between them
}
AMPLITUDE_PLOTS = {
    "plots/amplitude/x": Plot((("x_C", BLUE),)),
    "plots/amplitude/y": Plot((("y_C", ORANGE),)),
    "plots/amplitude/psi": Plot((("Ψ", GREEN),)),
}
SCENE = "scene"
TROUGH = "scene/trough"
EVENTS = "events"
STATUS = "status"
LEVELS = {"debug": "DEBUG", "info": "INFO", "warn": "WARN", "warning": "WARN", "error": "ERROR"}


@dataclass(frozen=True)
class SceneOptions:
    """How the 3D scene is drawn and how often (all lengths in metres, times in simulated seconds)."""

    displacement_scale: float = 50.0          # translation of the body (x_C, y_C, z_C) and the trail of P drawn
                                              # this many times larger
    rotation_scale: float = 10.0              # rotation of the body (phi, theta, Psi) drawn this many times larger
                                              # (Psi reaches 30 mrad in the undesired state: 17 degrees drawn)
    trough_size: tuple = (0.5, 1.2, 0.16)     # drawn box: width x, length y, height z [m]
    rotor_scale: float = 4.0                  # eccentric radius e drawn this many times larger
    force_scale: float = 1e-4                 # arrow length per newton of exciting force [m/N]
    scene_rate: float = 30.0                  # 3D frames per simulated second [Hz]
    trail_duration: float = 0.2               # length of the trail of P (five periods at 25 Hz) [s]
    batch_period: float = 0.5                 # simulated time between send_columns batches [s]
    plot_window: float = 30.0                 # time shown by the plots [s]
    raw_window: float = 1.0                   # time shown by the raw vibration traces (25 periods at 25 Hz) [s]

    def __post_init__(self):
        for name in ("displacement_scale", "rotation_scale", "rotor_scale", "force_scale", "scene_rate",
                     "trail_duration", "batch_period", "plot_window", "raw_window"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"rerun logger option {name} = {value!r}: expected a positive number")


def parse_sink(sink: str) -> tuple[str, str | None]:
    """(kind, argument) of a sink string, or ParameterError (a ValueError) listing the allowed forms."""
    if not isinstance(sink, str):
        raise ParameterError(f"rerun sink {sink!r} is not a string: allowed {SINK_FORMS}")
    kind, _, argument = sink.strip().partition(":")
    kind = kind.lower()
    if kind in ("off", "auto", "spawn") and not argument:
        return kind, None
    if kind == "connect":
        return kind, argument or DEFAULT_CONNECT_URL
    if kind == "save" and argument.endswith(".rrd") and len(argument) > 4:
        return kind, argument
    if kind == "serve" and (not argument or (argument.isdigit() and 0 < int(argument) < 65536)):
        return kind, argument or None
    raise ParameterError(f"rerun sink {sink!r} is not valid: allowed {SINK_FORMS}")


def viewer_executable() -> str | None:
    """Path of the ``rerun`` viewer executable (PATH, then beside the Python interpreter)."""
    found = shutil.which("rerun")
    beside = Path(sys.executable).parent / "rerun"
    return found or (str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None)


def has_display() -> bool:
    """True where a viewer window can open (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_listening(url: str, timeout: float = CONNECT_PROBE_TIMEOUT) -> bool:
    """True if something accepts TCP connections at the host and port of a rerun gRPC URL."""
    parsed = urlparse(url.removeprefix("rerun+"))
    try:
        with socket.create_connection((parsed.hostname or "127.0.0.1", parsed.port or 9876), timeout=timeout):
            return True
    except OSError:
        return False


class RerunLogger:
    """Buffers samples of the twin; a sender thread ships them to one Rerun sink in columnar batches.

    The caller's thread only appends (sample, status) to a list (about a microsecond); reading
    the values, the 3D frames, the state-change events, the columns and ``send_columns`` all run
    on the sender thread, so neither a slow viewer nor a batch ever stalls the node's step loop.
    Samples and statuses are immutable (frozen dataclasses with their own arrays).
    """

    def __init__(self, recording, rr, parameters: Parameters, point_p, options: SceneOptions,
                 description: str, lossless: bool):
        """Use ``RerunLogger.open``; this takes an already connected recording stream."""
        self.recording, self._rr, self.options, self.description = recording, rr, options, description
        self._lossless = lossless              # a file: wait for it; a viewer: drop rather than wait
        self._geometry = _Geometry(parameters, point_p, options)
        self._lock = threading.Lock()          # caller side: _records, _batch_start, _last_t, _closed
        self._records: list[tuple] = []
        self._batch_start: float | None = None
        self._last_t = 0.0
        self._closed = False
        self._dropped = 0
        self._trail: deque = deque()            # sender side: (t, point P) of the last trail_duration,
        self._next_scene_t = -math.inf          # the next 3D frame's time, the last state and slip count,
        self._last_state: str | None = None     # the amplitude windows
        self._last_slips: int | None = None
        self._amplitudes = RevolutionAmplitudes()
        self._sent_until = -math.inf
        self._log_static()
        self._queue: queue.Queue = queue.Queue(maxsize=MAX_PENDING)
        self._sender = threading.Thread(target=self._run_sender, daemon=True, name="rerun-sender")
        self._sender.start()

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def open(cls, sink: str, parameters: Parameters, point_p, **options) -> "RerunLogger | None":
        """A logger on ``sink`` (see ``parse_sink``), or None (logged) when it is off or unavailable.

        ``options`` are the fields of ``SceneOptions``. A malformed sink string or option raises
        ParameterError (a ValueError).
        """
        kind, argument = parse_sink(sink)
        scene_options = SceneOptions(**options)
        if kind == "off":
            return None
        if kind == "auto" and not (has_display() and viewer_executable()):
            LOG.info("rerun: no display or no 'rerun' viewer executable; live view off (rerun:=save:FILE.rrd records)")
            return None
        try:
            import rerun as rr
        except ImportError:
            LOG.warning("rerun: rerun-sdk is not installed (pip install rerun-sdk); live view off")
            return None
        recording = rr.RecordingStream(APPLICATION_ID)
        blueprint = build_blueprint(scene_options, parameters)
        description = _attach_sink(rr, recording, "spawn" if kind == "auto" else kind, argument, blueprint)
        if description is None:
            return None
        LOG.info("rerun: logging to %s", description)
        return cls(recording, rr, parameters, point_p, scene_options, description,
                   lossless=kind == "save")

    # --- logging --------------------------------------------------------------------------
    def log(self, sample, status=None) -> None:
        """Buffer one model sample (simulation.Sample) and the estimator's status (or None)."""
        with self._lock:
            if self._closed:
                return
            t = float(sample.t)
            if t < self._last_t:                # a reset: time starts again; a batch runs forward
                self._queue_batch()
            self._last_t = t
            self._records.append((sample, status))
            if self._batch_start is None:
                self._batch_start = t
            elif t - self._batch_start >= self.options.batch_period:
                self._queue_batch()

    def event(self, text: str, level: str = "info") -> None:
        """A line in the text log (state changes, losses of synchronism, rejected inputs)."""
        rr_level = LEVELS.get(str(level).lower())
        if rr_level is None:
            raise ValueError(f"event level {level!r} is not valid: allowed {', '.join(LEVELS)}")
        with self._lock:
            if not self._closed:
                self._enqueue(("event", self._last_t, str(text), rr_level))

    def flush(self, timeout: float = 10.0) -> bool:
        """Send what is buffered now; True once the sender has handed it to rerun (within ``timeout`` s)."""
        done = threading.Event()
        with self._lock:
            if self._closed:
                return True
            self._queue_batch()
            self._enqueue(done)
        return done.wait(timeout)

    def close(self) -> None:
        """Send the buffers and end the recording; bounded in time for a viewer that is gone."""
        with self._lock:
            if self._closed:
                return
            self._queue_batch()
            self._closed = True
        if self._lossless:                          # a file: wait for all of it
            self._queue.put(None)
            self._sender.join()
            self.recording.flush()
            self.recording.disconnect()
            return
        try:
            self._queue.put(None, timeout=CLOSE_TIMEOUT)
        except queue.Full:                          # the sender hangs in a send: leave it (a daemon)
            pass
        self._sender.join(CLOSE_TIMEOUT)
        delivered = _bounded(lambda: self.recording.flush(timeout_sec=CLOSE_TIMEOUT), CLOSE_TIMEOUT + 0.5)
        disconnected = _bounded(self.recording.disconnect, CLOSE_TIMEOUT)
        if not (delivered and disconnected):
            # rerun's at-exit flush would wait for the missing viewer without limit: skip it
            # (this process's other recordings are flushed by their own close()).
            LOG.warning("rerun: the viewer did not take the last data within %g s; dropped", CLOSE_TIMEOUT)
            self._rr.unregister_shutdown()

    # --- internals: caller's thread ---------------------------------------------------------
    def _queue_batch(self) -> None:
        if self._records:
            self._enqueue(("batch", self._records))
        self._records = []
        self._batch_start = None

    def _enqueue(self, item) -> None:
        if self._lossless:                          # a recording keeps every sample; a file always drains
            self._queue.put(item)
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:                          # a viewer does not keep up: drop, never wait
            self._dropped += 1
            if self._dropped == 1:
                LOG.warning("rerun: the sink does not keep up; dropping batches")

    # --- internals: sender thread ------------------------------------------------------------
    def _run_sender(self) -> None:
        while (item := self._queue.get()) is not None:
            if isinstance(item, threading.Event):
                item.set()
                continue
            try:
                self._send(item)
            except Exception as error:  # a rerun failure must not end the thread (or the node)
                LOG.warning("rerun: sending failed: %s", error)

    def _send(self, item: tuple) -> None:
        if item[0] == "event":
            self._send_event(*item[1:])
        else:
            self._send_batch(item[1])

    def _send_event(self, t: float, text: str, level: str) -> None:
        rr = self._rr
        self.recording.send_columns(EVENTS, indexes=[_time_column(rr, np.array([t]))],
                                    columns=rr.TextLog.columns(text=[text], level=[level]))

    def _send_batch(self, records: list) -> None:
        rr, rec = self._rr, self.recording
        if records and float(records[0][0].t) < self._sent_until:
            self._restart()                     # time went back (a reset): no trail or window across it
        samples, status_rows, scene_rows = [], [], []
        period = 1.0 / self.options.scene_rate
        status = None
        for sample, status in records:
            t = float(sample.t)
            samples.append(_sample_row(sample))
            self._remember_point(t, sample.point_position)
            if status is not None:
                status_rows.append(_status_row(t, status))
                self._note_status(t, status)
            if t >= self._next_scene_t:
                scene_rows.append(self._geometry.scene_row(sample, self._trail))
                self._next_scene_t = _next_frame_time(self._next_scene_t, t, period)
        if not samples:
            return
        rows = np.asarray(samples)
        self._sent_until = rows[-1, 0]
        _send_plots(rr, rec, rows[:, 0], rows[:, 1:], SAMPLE_PLOTS)
        times, amplitudes = self._amplitudes.add(rows[:, 0], rows[:, -1], rows[:, RAW_COLUMNS])
        if len(times):
            _send_plots(rr, rec, times, amplitudes, AMPLITUDE_PLOTS)
        if status_rows:
            status_array = np.asarray(status_rows)
            _send_plots(rr, rec, status_array[:, 0], status_array[:, 1:], STATUS_PLOTS)
        if status is not None:
            rec.set_time(TIMELINE, duration=float(records[-1][0].t))
            rec.log(STATUS, rr.TextDocument(status_table(records[-1][0], status), media_type="text/markdown"))
        if scene_rows:
            self._geometry.send_scene(rr, rec, scene_rows)

    def _restart(self) -> None:
        self._trail.clear()
        self._next_scene_t = -math.inf
        self._amplitudes = RevolutionAmplitudes()

    def _remember_point(self, t: float, position: np.ndarray) -> None:
        trail = self._trail
        trail.append((t, position))
        while trail[0][0] < t - self.options.trail_duration:
            trail.popleft()

    def _note_status(self, t: float, status) -> None:
        """Events for a change of the estimator's state and for each new slip (loss of synchronism),
        with the speed, the load and the synchronizing moment at that moment."""
        state, slips = str(getattr(status.state, "value", status.state)), int(status.slip_count)
        if state != self._last_state:
            if self._last_state is not None:
                self._send_event(t, f"{self._last_state} → {state} at {status.omega:.1f} rad/s (predicted: "
                                    f"{status.predicted_state}); ΔM {status.delta_m_load:+.2f} N m, M_sync,max "
                                    f"{_number(status.m_sync_max):.2f} N m", "INFO")
            self._last_state = state
        if self._last_slips is not None and slips > self._last_slips:
            self._send_event(t, f"slip {slips} at {status.omega:.1f} rad/s: ΔM {status.delta_m_load:+.2f} N m against "
                                f"M_sync,max {_number(status.m_sync_max):.2f} N m "
                                f"(margin {_number(status.margin):+.2f})",
                             "WARN")
        self._last_slips = slips

    def _log_static(self) -> None:
        rr, rec = self._rr, self.recording
        for path, plot in {**SAMPLE_PLOTS, **STATUS_PLOTS, **AMPLITUDE_PLOTS}.items():
            names, colors = [label for label, _ in plot.lines], [color for _, color in plot.lines]
            style = (rr.SeriesPoints(names=names, colors=colors, marker_sizes=[1.5] * len(names)) if plot.points
                     else rr.SeriesLines(names=names, colors=colors, widths=[1.5] * len(names)))
            rec.log(path, style, static=True)
        self._geometry.log_static(rr, rec)


def _next_frame_time(previous: float, t: float, period: float) -> float:
    """When the next 3D frame is due: on the frame grid (scene_rate on average at any sample
    rate), or one period after ``t`` after a gap or at the start."""
    following = previous + period
    return following if following > t else t + period


def _number(value) -> float:
    """A status field as float; NaN where the estimator has no value yet (None)."""
    return math.nan if value is None else float(value)


RAW_COLUMNS = [7, 8, 9]   # x_C [mm], y_C [mm], Psi [mrad] in a _sample_row


def _sample_row(sample) -> tuple:
    """(t, the SAMPLE_PLOTS values in order, unwrapped phi1) of one sample [s; rad/s, rad, mm, mrad, N m; rad]."""
    body = sample.body
    return (sample.t, sample.omega[0], sample.omega[1], sample.setpoint, sample.omega_s,
            sample.alpha % TWO_PI, math.pi, MILLI * body[0], MILLI * body[1], MILLI * body[3],
            sample.m_el[0], sample.m_el[1], sample.phi[0])


def _status_row(t: float, status) -> tuple:
    """(t, then the STATUS_PLOTS values in order) [N m]: |dM| against M_sync,max (eq 4.2)."""
    return (t, abs(float(status.delta_m_load)), _number(status.m_sync_max))


def status_table(sample, status) -> str:
    """The status panel (markdown): state, speed, phase lag, load against M_sync,max, Table 2 class."""
    transition = status.nearest_transition
    nearest = "none" if transition is None or not math.isfinite(transition) else f"{transition:.1f} rad/s"
    return (f"**State: {status.state}** (predicted at this speed: {status.predicted_state}), t = {sample.t:.1f} s\n\n"
            "| ω | setpoint ω_s | δ = α − π | ΔM | M_sync,max | margin | c, Table 2 | slips | next change |\n"
            "|---|---|---|---|---|---|---|---|---|\n"
            f"| {status.omega:.1f} rad/s | {sample.setpoint:.1f} rad/s | {math.degrees(status.phase_lag):+.1f}° "
            f"| {status.delta_m_load:+.2f} N m | {_number(status.m_sync_max):.2f} N m "
            f"| {_number(status.margin):+.2f} N m "
            f"| {_number(status.c_factor):.2f} {status.machine_class} | {status.slip_count} | {nearest} |\n")


class RevolutionAmplitudes:
    """First-harmonic amplitudes of the body coordinates over each revolution of rotor 1.

    The body vibrates at the rotor speed, so over one revolution q(t) = c + a cos(phi1) + b sin(phi1);
    a least-squares fit on the samples of that revolution gives the amplitude hypot(a, b), exact for
    a steady vibration at any sampling of at least ``min_samples`` per window (100 Hz gives 4 per
    revolution at 25 Hz, where the raw trace aliases). A window closes at the first revolution
    boundary after ``min_samples`` samples, or after ``max_window`` seconds (rotors at rest);
    its amplitude is stamped with its last sample's time. Samples of an unfinished window wait
    for the next batch.
    """

    def __init__(self, min_samples: int = 4, max_window: float = 0.5):
        self.min_samples, self.max_window = min_samples, max_window
        self._pending = (np.empty(0), np.empty(0), np.empty((0, 0)))

    def add(self, t: np.ndarray, phi1: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Append samples (t ascending, phi1 unwrapped [rad], values: one column per coordinate);
        (end times, amplitudes per column) of the windows completed so far."""
        if len(self._pending[0]):
            t, phi1, values = (np.concatenate([old, new]) for old, new in zip(self._pending, (t, phi1, values)))
        ends = self._window_ends(t, phi1)
        first = ends[-1] if ends else 0
        self._pending = (t[first:], phi1[first:], values[first:])
        if not ends:
            return np.empty(0), np.empty((0, values.shape[1]))
        starts = [0] + ends[:-1]
        design = np.column_stack([np.ones(first), np.cos(phi1[:first]), np.sin(phi1[:first])])
        normal = np.add.reduceat(design[:, :, None] * design[:, None, :], starts, axis=0)
        right = np.add.reduceat(design[:, :, None] * values[:first, None, :], starts, axis=0)
        coefficients = np.linalg.pinv(normal, rcond=1e-9) @ right          # windows x (c, a, b) x columns
        return t[np.array(ends) - 1], np.hypot(coefficients[:, 1], coefficients[:, 2])

    def _window_ends(self, t: np.ndarray, phi1: np.ndarray) -> list[int]:
        """Indices one past the end of each complete window."""
        boundaries = list(np.flatnonzero(np.diff(np.floor(phi1 / TWO_PI))) + 1) + [len(t)]
        ends, start = [], 0
        for boundary in boundaries:
            while (cut := max(int(np.searchsorted(t, t[start] + self.max_window)),
                              start + self.min_samples)) < boundary:
                ends.append(cut)                 # no revolution within max_window
                start = cut
            if boundary < len(t) and boundary - start >= self.min_samples:
                ends.append(boundary)
                start = boundary
        return ends


def _time_column(rr, times: np.ndarray):
    """The sim_time index, rounded to whole nanoseconds (rerun truncates t * 1e9 itself)."""
    nanoseconds = np.round(np.asarray(times, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=nanoseconds.astype("timedelta64[ns]"))


def _send_plots(rr, recording, times: np.ndarray, values: np.ndarray, plots: dict) -> None:
    """One send_columns per plot entity; ``values`` holds the plots' lines side by side."""
    index = [_time_column(rr, times)]
    first = 0
    for path, plot in plots.items():
        width = len(plot.lines)
        block = values[:, first:first + width]
        first += width
        recording.send_columns(path, indexes=index,
                               columns=rr.Scalars.columns(scalars=block.ravel()).partition([width] * len(block)))


class _Geometry:
    """The drawn trough, rotors, exciting force and trail of P (eqs 2.1, 2.3)."""

    def __init__(self, parameters: Parameters, point_p, options: SceneOptions):
        c = parameters.conveyor
        self.options = options
        self.point_p = np.asarray(point_p, dtype=float).reshape(3)
        self.axes = np.array([[c.zeta10, c.xi10, c.eta10], [-c.zeta10, c.xi10, c.eta10]])
        self.unbalance = c.m_w * c.e        # [kg m] of one vibrator
        self.drawn_radius = c.e * options.rotor_scale

    def scene_row(self, sample, trail: deque) -> tuple:
        """What one 3D frame needs: t, body coordinates, rotor angles and speeds, trail of P."""
        trail_points = np.array([position for _, position in trail])
        scale = self.options.displacement_scale
        drawn_trail = self.point_p + scale * (trail_points - self.point_p)
        return (sample.t, sample.body.copy(), sample.phi.copy(), sample.omega.copy(), drawn_trail)

    def send_scene(self, rr, recording, rows: list) -> None:
        times = np.array([row[0] for row in rows])
        body = np.array([row[1] for row in rows])
        phi = np.array([row[2] for row in rows])
        omega = np.array([row[3] for row in rows])
        index = [_time_column(rr, times)]
        options = self.options
        recording.send_columns(TROUGH, indexes=index, columns=rr.Transform3D.columns(
            translation=options.displacement_scale * body[:, :3],
            quaternion=_quaternions(options.rotation_scale * body[:, [5, 4, 3]])))
        masses = self.mass_positions(phi)
        recording.send_columns(f"{TROUGH}/rotors/masses", indexes=index, columns=rr.Points3D.columns(
            positions=masses.reshape(-1, 3)).partition([2] * len(rows)))
        cranks = np.stack([np.broadcast_to(self.axes, masses.shape), masses], axis=2)   # frames x 2 x 2 x 3
        recording.send_columns(f"{TROUGH}/rotors/cranks", indexes=index, columns=rr.LineStrips3D.columns(
            strips=list(cranks.reshape(-1, 2, 3))).partition([2] * len(rows)))
        origin = self.axes.mean(axis=0)
        recording.send_columns(f"{TROUGH}/force", indexes=index, columns=rr.Arrows3D.columns(
            vectors=self.options.force_scale * exciting_force(phi, omega, self.unbalance),
            origins=np.tile(origin, (len(rows), 1))))
        recording.send_columns(f"{SCENE}/trail", indexes=index, columns=rr.LineStrips3D.columns(
            strips=[row[4] for row in rows]).partition([1] * len(rows)))

    def mass_positions(self, phi: np.ndarray) -> np.ndarray:
        """Drawn eccentric masses (frames x 2 x 3): (e cos phi1, +e sin phi1), (e cos phi2, -e sin phi2)."""
        r = self.drawn_radius
        offsets = np.stack([np.stack([r * np.cos(phi[:, 0]), r * np.sin(phi[:, 0])], axis=-1),
                            np.stack([r * np.cos(phi[:, 1]), -r * np.sin(phi[:, 1])], axis=-1)], axis=1)
        positions = np.broadcast_to(self.axes, (len(phi), 2, 3)).copy()
        positions[:, :, :2] += offsets
        return positions

    def log_static(self, rr, recording) -> None:
        """The parts that do not change: the trough's outline, rotor circles, styles, labels.

        Colours are mid-tones that read on the viewer's light and dark themes; the labels sit at
        fixed places beside what they name (on the moving masses or the arrow they would overlap).
        """
        recording.log(SCENE, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        half = 0.5 * np.asarray(self.options.trough_size, dtype=float)
        recording.log(f"{TROUGH}/body", rr.Boxes3D(half_sizes=[half], colors=[STEEL], fill_mode="MajorWireframe",
                                                   radii=[0.003]), static=True)
        angles = np.linspace(0.0, 2.0 * math.pi, 49)
        circle = np.stack([self.drawn_radius * np.cos(angles), self.drawn_radius * np.sin(angles),
                           np.zeros_like(angles)], axis=-1)
        axis_segment = np.array([[0.0, 0.0, -0.06], [0.0, 0.0, 0.06]])
        strips = [a + circle for a in self.axes] + [a + axis_segment for a in self.axes]
        recording.log(f"{TROUGH}/rotors/axes", rr.LineStrips3D(strips, colors=[GREY], radii=[0.002]), static=True)
        recording.log(f"{TROUGH}/rotors/masses", rr.Points3D.from_fields(radii=[0.025], colors=[BLUE, ORANGE]),
                      static=True)
        recording.log(f"{TROUGH}/rotors/cranks", rr.LineStrips3D.from_fields(radii=[0.005], colors=[BLUE, ORANGE]),
                      static=True)
        recording.log(f"{TROUGH}/force", rr.Arrows3D.from_fields(colors=[RED], radii=[0.008]), static=True)
        recording.log(f"{SCENE}/trail", rr.LineStrips3D.from_fields(colors=[GREEN], radii=[0.004]), static=True)
        below = (0.0, -self.drawn_radius - 0.05, 0.0)       # toward the viewer, clear of the circles
        labels = {"vibrator 1": self.axes[0] + below, "vibrator 2": self.axes[1] + below,
                  "trough": (half[0], -half[1], half[2]), "y: along the trough": (0.0, half[1], half[2])}
        recording.log(f"{TROUGH}/labels", rr.Points3D(list(labels.values()), labels=list(labels), radii=[0.004],
                                                       colors=LABEL_COLORS, show_labels=True),
                      static=True)


def exciting_force(phi: np.ndarray, omega: np.ndarray, unbalance: float) -> np.ndarray:
    """Resultant centrifugal force of both vibrators in body axes (frames x 3) [N].

    F = m_w e [omega1^2 (cos phi1, sin phi1) + omega2^2 (cos phi2, -sin phi2)] (eq 2.1 positions);
    alpha = pi gives a force along y only, alpha = 0 along x (docs/model.md).
    """
    w2 = omega ** 2
    fx = unbalance * (w2[:, 0] * np.cos(phi[:, 0]) + w2[:, 1] * np.cos(phi[:, 1]))
    fy = unbalance * (w2[:, 0] * np.sin(phi[:, 0]) - w2[:, 1] * np.sin(phi[:, 1]))
    return np.stack([fx, fy, np.zeros_like(fx)], axis=-1)


def _quaternions(rotation_vectors: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation vectors (frames x 3, about x, y, z) [rad]."""
    angle = np.linalg.norm(rotation_vectors, axis=1)
    # sin(a/2)/a -> 1/2 as a -> 0
    factor = np.where(angle > 1e-12, np.sin(0.5 * angle) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.column_stack([rotation_vectors * factor[:, None], np.cos(0.5 * angle)])


def nice_ceiling(value: float) -> float:
    """The smallest of 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 times a power of ten that is >= ``value`` (> 0)."""
    decade = 10.0 ** math.floor(math.log10(value))
    return next(step * decade for step in (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10) if step * decade >= value * (1 - 1e-12))


def plot_ranges(parameters: Parameters) -> dict[str, tuple[float, float]]:
    """Fixed y ranges of the plots, from the parameters (padded: no line lies on a border).

    Vibration: y_C from the desired state alpha = pi, x_C and Psi from the undesired alpha = 0
    (eq 2.15 in general motion at the base speed; 1.4 and 3 times, for the lag under load and the
    speeds below). Speed to 1.05 omega_max, torque to 1.1 M_k, the synchronizing moment to
    1.3 M_sync,max (eq 4.2 at the base speed) or 1.5 M_n, whichever is larger.
    """
    from .model import analysis

    omega = parameters.omega_base
    desired = np.abs(analysis.general_steady_state(parameters, omega, math.pi, damping=True)) * MILLI
    undesired = np.abs(analysis.general_steady_state(parameters, omega, 0.0, damping=True)) * MILLI
    top_x = nice_ceiling(max(3.0 * undesired[0], 0.1))
    top_y = nice_ceiling(max(1.4 * desired[1], 0.1))
    top_psi = nice_ceiling(max(3.0 * undesired[3], 0.1))
    top_speed = 1.05 * parameters.omega_max
    top_torque = nice_ceiling(1.1 * parameters.motor.breakdown_torque)
    top_sync = nice_ceiling(max(1.3 * float(analysis.general_sync_moment_amplitude(parameters, omega, damping=True)),
                                1.5 * parameters.motor.rated_torque))
    pad = 0.04
    return {
        "plots/speed": (-pad * top_speed, top_speed),
        "plots/phase": (-0.35, TWO_PI + 0.35),
        "plots/amplitude/x": (-pad * top_x, top_x), "plots/raw/x": (-top_x, top_x),
        "plots/amplitude/y": (-pad * top_y, top_y), "plots/raw/y": (-top_y, top_y),
        "plots/amplitude/psi": (-pad * top_psi, top_psi), "plots/raw/psi": (-top_psi, top_psi),
        "plots/sync": (-pad * top_sync, top_sync),
        "plots/torque": (-top_torque, top_torque),
    }


def build_blueprint(options: SceneOptions, parameters: Parameters):
    """The viewer layout: the trough, the status table and the events on the left, the plots on the right."""
    import rerun.blueprint as rrb

    ranges = plot_ranges(parameters)

    def window(seconds):
        return rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
                                    end=rrb.TimeRangeBoundary.cursor_relative())

    def plot(origin, name, seconds=options.plot_window):
        # No legend box (it would hide data): the view's name says which colour is which.
        return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=window(seconds),
                                  axis_y=rrb.ScalarAxis(range=ranges[origin], zoom_lock=False),
                                  plot_legend=rrb.PlotLegend(visible=False))

    def vibration(kind, seconds, title):
        return rrb.Horizontal(plot(f"plots/{kind}/x", f"x_C [mm]{title}", seconds),
                              plot(f"plots/{kind}/y", f"y_C [mm]{title}", seconds),
                              plot(f"plots/{kind}/psi", f"Ψ [mrad]{title}", seconds),
                              name=("Vibration: amplitude per revolution" if kind == "amplitude"
                                    else f"Vibration: raw traces (last {seconds:g} s)"))

    scene = rrb.Spatial3DView(
        origin=SCENE, name=f"Trough (motion ×{options.displacement_scale:g}, rotation ×{options.rotation_scale:g}): "
                           "vibrators 1 blue, 2 orange, exciting force red, path of P green",
        eye_controls=rrb.EyeControls3D(position=(0.45, -1.05, 1.0), look_target=(0.0, -0.05, -0.05),
                                       eye_up=(0.0, 0.0, 1.0)),
        line_grid=rrb.LineGrid3D(visible=False))
    events = rrb.TextLogView(origin=EVENTS, name="Events", columns=rrb.archetypes.TextLogColumns(
        text_log_columns=[rrb.encodings.TextLogColumn(kind, visible=kind != "EntityPath")
                          for kind in ("EntityPath", "LogLevel", "Body")]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, rrb.TextDocumentView(origin=STATUS, name="Status"), events, row_shares=[4.5, 1.5, 2]),
            rrb.Vertical(
                plot("plots/speed", "Rotor speeds [rad/s]: ω1 blue, ω2 orange, setpoint grey, inverter ω_s green"),
                plot("plots/phase",
                     "Phase difference α = φ2 − φ1 in [0, 2π) [rad]: desired π (grey), undesired 0 = 2π"),
                rrb.Tabs(vibration("amplitude", options.plot_window, " amplitude"),
                         vibration("raw", options.raw_window, "")),
                rrb.Tabs(plot("plots/sync", "Load |ΔM| (red) against M_sync,max (blue) [N m]: the gap is the margin"),
                         plot("plots/torque", "Motor torques [N m]: M_el1 blue, M_el2 orange"))),
            column_shares=[1.1, 1]),
        collapse_panels=True)


def _attach_sink(rr, recording, kind: str, argument: str | None, blueprint) -> str | None:
    """Connect ``recording`` to its sink; a description, or None (warned) if it is unavailable."""
    if kind == "save":
        folder = Path(argument).resolve().parent
        if not folder.is_dir():
            LOG.warning("rerun: cannot save to %s: folder %s does not exist; live view off", argument, folder)
            return None
        recording.save(argument, default_blueprint=blueprint)
        return f"file {argument}"
    if kind == "serve":
        url = recording.serve_grpc(grpc_port=int(argument) if argument else None, default_blueprint=blueprint,
                                   server_memory_limit="512MiB")
        return f"gRPC server {url} (rerun --connect {url})"
    if kind == "connect":
        if not viewer_listening(argument):
            LOG.warning("rerun: no viewer listens at %s; live view off (start `rerun` first)", argument)
            return None
        # connect_grpc(default_blueprint=...) waits for a peer that accepts TCP but never answers once the
        # blueprint outgrows the first gRPC window; sent after the connect it is buffered like any data.
        recording.connect_grpc(argument)
        recording.send_blueprint(blueprint, make_active=True, make_default=True)
        return f"viewer at {argument}"
    return _spawn(rr, recording, blueprint)


def _spawn(rr, recording, blueprint) -> str | None:
    executable = viewer_executable()
    if not has_display() or executable is None:
        LOG.warning("rerun: cannot spawn a viewer (%s); live view off",
                    "no DISPLAY/WAYLAND_DISPLAY" if executable else "no 'rerun' executable")
        return None
    try:
        rr.spawn(executable_path=executable, recording=recording, default_blueprint=blueprint)
    except Exception as error:  # rerun raises RuntimeError/OSError variants; the node must go on
        LOG.warning("rerun: spawning the viewer failed (%s); live view off", error)
        return None
    return f"spawned viewer ({executable})"


def _bounded(action, timeout: float) -> bool:
    """Run ``action`` in a daemon thread; True if it returned without error within ``timeout`` [s]."""
    outcome = []

    def run():
        try:
            action()
            outcome.append(True)
        except RuntimeError as error:  # rerun's "Flush timed out": the viewer is gone
            LOG.warning("rerun: %s", error)

    worker = threading.Thread(target=run, daemon=True, name="rerun-close")
    worker.start()
    worker.join(timeout)
    return bool(outcome)
