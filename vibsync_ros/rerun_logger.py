"""Live view of the running twin in Rerun (rerun-sdk 0.41): 3D scene, time series, status, events (docs/live_view.md).

Contract: ``RerunLogger.open(sink, parameters, point_p)`` gives a logger, or None for the sink ``off``
(``parse_sink``: off, auto, spawn, connect[:URL], save:PATH.rrd, serve[:PORT]); then
``log(sample, status)`` per output sample (the node) or ``log_rows(rows, prediction)`` per block of
the compiled path's rows (vibsync-sim), ``event(text, level)`` for rejected inputs and resets,
``set_faults(active, maintenance_margin)`` when the faults change, ``close()`` at the end. The
caller's thread only appends to a list or queues a block and never blocks; a sender thread turns
each batch into a live_view.Block of arrays and sends one ``send_columns`` call per entity, the 3D
scene decimated to ``scene_rate`` frames per simulated second. A missing or silent viewer never
blocks: ``connect`` probes the TCP port first, a full queue drops batches (warned once), ``close()``
bounds the final flush. One explicit ``rr.RecordingStream("vibsync_ros")`` per logger (never the
global ``rr.log``); rerun is imported only inside ``open``, so the package runs without rerun-sdk.

``build_blueprint`` lays out the view (what it shows: live_view.py, docs/live_view.md).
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
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from .display import PHASE_VIEW
from .live_view import (  # noqa: F401  (the names the live view's users and tests read here)
    AMPLITUDE_PLOTS,
    EVENTS,
    RECENT,
    SAMPLE_PLOTS,
    SCENE,
    SEGMENT_GAP,
    STATE_COLORS,
    STATUS,
    STATUS_PLOTS,
    TIMELINE,
    LiveView,
    RevolutionAmplitudes,
    block_of_records,
    block_of_rows,
    exciting_force,
    frame_indices,
)
from .model.parameters import ParameterError, Parameters

LOG = logging.getLogger(__name__)

APPLICATION_ID = "vibsync_ros"
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
SINK_FORMS = "off, auto, spawn, connect, connect:URL, save:PATH.rrd, serve, serve:PORT"
CONNECT_PROBE_TIMEOUT = 0.25   # [s] TCP probe of a viewer before connect_grpc
CLOSE_TIMEOUT = 1.0            # [s] bound on the final flush / disconnect of a gRPC sink
MAX_PENDING = 200              # batches and events waiting for the sender thread; more are dropped (viewer
                               # sinks) or waited for (save: a recording is complete)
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
    trail_reach: float = 0.15                 # the drawn trail of P is shortened to reach at most this far [m]
    batch_period: float = 0.5                 # simulated time between send_columns batches [s]
    plot_window: float = 30.0                 # time shown by the plots [s]
    raw_window: float = 1.0                   # time shown by the raw vibration traces (25 periods at 25 Hz) [s]

    def __post_init__(self):
        for name in ("displacement_scale", "rotation_scale", "rotor_scale", "force_scale", "scene_rate",
                     "trail_duration", "trail_reach", "batch_period", "plot_window", "raw_window"):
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

    The caller's thread only appends (sample, status) to a list (about a microsecond) or queues a
    block of rows; reading the values, the 3D frames, the events, the columns and ``send_columns``
    all run on the sender thread (live_view.LiveView), so neither a slow viewer nor a batch ever
    stalls the node's step loop. Samples, statuses and rows handed over are not changed afterwards.
    """

    def __init__(self, recording, rr, parameters: Parameters, point_p, options: SceneOptions,
                 description: str, lossless: bool):
        """Use ``RerunLogger.open``; this takes an already connected recording stream."""
        self.recording, self._rr, self.options, self.description = recording, rr, options, description
        self._lossless = lossless              # a file: wait for it; a viewer: drop rather than wait
        self._point_p = point_p
        self._view = LiveView(rr, recording, parameters, point_p, options)
        self._lock = threading.Lock()          # caller side: _records, _batch_start, _last_t, _closed
        self._records: list[tuple] = []
        self._batch_start: float | None = None
        self._last_t = 0.0
        self._closed = False
        self._dropped = 0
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

    def log_rows(self, rows, predict) -> None:
        """Queue a block of the compiled path's rows (batch.ROW_FIELDS, time ascending) as one batch, with the
        run's estimator's ``prediction`` (omega -> predicted state, nearest transition) for the Status panel,
        which is drawn every ``batch_period`` of the rows."""
        with self._lock:
            if self._closed or not len(rows):
                return
            self._queue_batch()
            self._last_t = float(rows[-1, 0])
            self._enqueue(("rows", rows, predict))

    def event(self, text: str, level: str = "info") -> None:
        """A line in the text log (state changes, losses of synchronism, rejected inputs)."""
        rr_level = LEVELS.get(str(level).lower())
        if rr_level is None:
            raise ValueError(f"event level {level!r} is not valid: allowed {', '.join(LEVELS)}")
        with self._lock:
            if not self._closed:
                self._queue_batch()
                self._enqueue(("event", self._last_t, str(text), rr_level))

    def set_faults(self, active, maintenance_margin: float = math.nan, t: float | None = None,
                   static_margin: float = math.nan) -> None:
        """The faults in effect (FaultParameters.active()) from model time t (default: the last sample's) and,
        with one motor without supply, its rotor's maintenance margin [N m] by look-ahead and the analysis'
        static one: shown in the Status panel, an event when they change."""
        with self._lock:
            if not self._closed:
                self._queue_batch()
                self._enqueue(("faults", self._last_t if t is None else float(t), tuple(active),
                               float(maintenance_margin), float(static_margin)))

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
        kind = item[0]
        if kind == "event":
            self._view.event(*item[1:])
        elif kind == "faults":
            self._view.set_faults(*item[1:])
        elif kind == "rows":
            self._view.send_block(block_of_rows(item[1], item[2], self._point_p))
        else:
            self._view.send_block(block_of_records(item[1]))

    def _log_static(self) -> None:
        rr, rec = self._rr, self.recording
        for path, plot in {**SAMPLE_PLOTS, **STATUS_PLOTS, **AMPLITUDE_PLOTS}.items():
            names, colors = [label for label, _ in plot.lines], [color for _, color in plot.lines]
            # alpha's points take their colour per sample (the state's): a static colour would shadow it
            style = (rr.SeriesPoints(names=names, marker_sizes=[1.5] * len(names)) if plot.points
                     else rr.SeriesLines(names=names, colors=colors, widths=[1.5] * len(names)))
            rec.log(path, style, static=True)
        self._view.geometry.log_static(rr, rec)


PHASE_RANGE = (PHASE_VIEW[0] - 0.3, PHASE_VIEW[1] + 0.3)
"""[rad] the alpha plot's fixed y range: PHASE_VIEW with room, so no trace lies on a border."""


def build_blueprint(options: SceneOptions, parameters: Parameters):
    """The viewer layout: the trough, the status and the recent events on the left, the plots on the right."""
    import rerun.blueprint as rrb

    def window(seconds):
        return rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
                                    end=rrb.TimeRangeBoundary.cursor_relative())

    def plot(origin, name, seconds=options.plot_window, y_range=None):
        # No legend box (it would hide data): the view's name says which colour is which. The y range
        # follows the data shown unless given.
        return rrb.TimeSeriesView(origin=origin, name=name, time_ranges=window(seconds),
                                  axis_y=rrb.ScalarAxis(range=y_range, zoom_lock=False),
                                  plot_legend=rrb.PlotLegend(visible=False))

    def vibration(kind, seconds, title):
        return rrb.Horizontal(plot(f"plots/{kind}/xy", f"x_C blue, y_C orange [mm]{title}", seconds),
                              plot(f"plots/{kind}/psi", f"Ψ purple [mrad]{title}", seconds),
                              name=("Vibration: amplitude per revolution" if kind == "amplitude"
                                    else f"Vibration: raw traces (last {seconds:g} s)"))

    scene = rrb.Spatial3DView(
        origin=SCENE, name=f"Trough (motion ×{options.displacement_scale:g}, rotation ×{options.rotation_scale:g}; "
                           "outline: state colour): vibrators 1 blue, 2 orange, force red, path of P green",
        eye_controls=rrb.EyeControls3D(position=(0.45, -1.05, 1.0), look_target=(0.0, -0.05, -0.05),
                                       eye_up=(0.0, 0.0, 1.0)),
        line_grid=rrb.LineGrid3D(visible=False))
    events = rrb.Tabs(
        rrb.TextDocumentView(origin=RECENT, name="Events up to the time shown (newest first)"),
        rrb.TextLogView(origin=EVENTS, name="Event log (whole recording)", columns=rrb.archetypes.TextLogColumns(
            text_log_columns=[rrb.encodings.TextLogColumn(kind, visible=kind != "EntityPath")
                              for kind in ("EntityPath", "LogLevel", "Body")])))
    phase = plot("plots/phase", "α = φ2 − φ1 [rad] by state: green desired (π), amber undesired (0), red slipping",
                 y_range=PHASE_RANGE)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, rrb.TextDocumentView(origin=STATUS, name="Status"), events, row_shares=[3.3, 2.7, 2]),
            rrb.Vertical(
                plot("plots/speed", "Rotor speeds [rad/s]: ω1 blue, ω2 orange, setpoint grey, inverter ω_s green"),
                phase,
                rrb.Tabs(vibration("amplitude", options.plot_window, " amplitude"),
                         vibration("raw", options.raw_window, "")),
                rrb.Tabs(plot("plots/sync", "Load |ΔM| red against M_sync,max blue [N m]: the gap is the margin"),
                         plot("plots/torque", "Motor torques [N m]: M_el1 blue, M_el2 orange")),
                row_shares=[1, 1, 1.2, 1]),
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
