"""What the live view draws, computed on the Rerun logger's sender thread (rerun_logger.RerunLogger).

The logger hands ``LiveView.send`` blocks of output samples (``Block``: arrays, one row per
sample) made either from Sample and SyncStatus objects (the node, ``block_of_records``) or from
the compiled path's rows (vibsync-sim, ``block_of_rows``); everything after that is columnar: one
``send_columns`` per entity and block, and a Python loop only over the 3D frames (scene_rate per
simulated second) and over the events.

Timeline: ``sim_time`` is the model time of the first segment. A reset (model time going back)
starts a new segment SEGMENT_GAP after the end of the last one on that timeline, with a cleared
plot between, so the viewer keeps the segments apart; the Status panel shows the model time.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from . import live_view_text as text
from .display import phase_in_view
from .model import analysis, kinematics
from .model.batch import ROW
from .model.estimator import STATES
from .model.parameters import Parameters

TIMELINE = "sim_time"
SEGMENT_GAP = 1.0               # [s] of the timeline between the end of a segment and the next after a reset
MILLI = 1e3                     # m -> mm, rad -> mrad in the plots
TWO_PI = 2.0 * math.pi
BLUE, ORANGE, GREY, GREEN, RED = (31, 119, 180), (255, 127, 14), (127, 127, 127), (44, 160, 44), (214, 39, 40)
AMBER, PURPLE = (230, 160, 0), (148, 103, 189)
STEEL = (70, 110, 160)          # the trough's outline before the first status
LABEL_COLORS = [BLUE, (220, 105, 0), (90, 135, 190), (90, 135, 190)]   # contrast >= 3:1 on light and dark
STATE_COLORS = {"starting": (150, 150, 150), "desired": (40, 170, 70), "undesired": AMBER,
                "unsynchronized": RED}
"""The state's colour: the trough's outline and the alpha trace (the Status panel names it)."""
_STATE_COLORS = np.array([STATE_COLORS[state] for state in STATES] + [STEEL], dtype=np.uint8)  # code -1: none


@dataclass(frozen=True)
class Plot:
    """One time-series entity: its lines (legend label, RGB), drawn as lines or as points."""

    lines: tuple
    points: bool = False


# Time series: one entity per plot, one scalar per line, in the order of the columns of Block.plot_values.
SAMPLE_PLOTS = {
    "plots/speed": Plot((("ω1", BLUE), ("ω2", ORANGE), ("setpoint", GREY), ("inverter ω_s", GREEN))),
    "plots/phase/alpha": Plot((("α", RED),), points=True),     # points: a slip wraps without a vertical line
    "plots/phase/desired": Plot((("π: desired", GREEN),)),
    "plots/phase/undesired": Plot((("0: undesired", AMBER),)),
    "plots/raw/xy": Plot((("x_C", BLUE), ("y_C", ORANGE))),
    "plots/raw/psi": Plot((("Ψ", PURPLE),)),
    "plots/torque": Plot((("M_el1", BLUE), ("M_el2", ORANGE))),
}
STATUS_PLOTS = {
    "plots/sync": Plot((("|ΔM|", RED), ("M_sync,max", BLUE))),     # the margin is the gap between them
}
AMPLITUDE_PLOTS = {
    "plots/amplitude/xy": Plot((("x_C", BLUE), ("y_C", ORANGE))),
    "plots/amplitude/psi": Plot((("Ψ", PURPLE),)),
}
SCENE = "scene"
TROUGH = "scene/trough"
EVENTS = "events"
RECENT = "events_recent"
STATUS = "status"


@dataclass(frozen=True)
class Block:
    """Output samples as arrays (one row each) [SI]; ``state`` is the estimator.STATES code, -1 without a status."""

    t: np.ndarray
    omega: np.ndarray           # n x 2
    setpoint: np.ndarray
    omega_s: np.ndarray
    alpha: np.ndarray
    body: np.ndarray            # n x 6: x_C, y_C, z_C, Psi, theta, phi
    m_el: np.ndarray            # n x 2
    phi: np.ndarray             # n x 2, unwrapped
    point: np.ndarray           # n x 3: P in world axes
    state: np.ndarray
    slip_count: np.ndarray
    mean_omega: np.ndarray      # the estimator's filtered mean speed
    delta_m_load: np.ndarray
    m_sync_max: np.ndarray
    margin: np.ndarray
    phase_lag: np.ndarray
    status: object = None       # records: the estimator's SyncStatus after the last row (or None)
    predict: object = None      # rows: the estimator's prediction(omega) -> (predicted state, nearest transition)

    def plot_values(self) -> np.ndarray:
        """The SAMPLE_PLOTS lines side by side [rad/s, rad, mm, mrad, N m]."""
        n = len(self.t)
        return np.column_stack([self.omega, self.setpoint, self.omega_s, phase_in_view(self.alpha),
                                np.full(n, math.pi), np.zeros(n), MILLI * self.body[:, [0, 1, 3]], self.m_el])


def block_of_records(records: list) -> Block:
    """A Block of (Sample, SyncStatus or None) pairs (the node's path)."""
    samples = [sample for sample, _ in records]
    statuses = [status for _, status in records]

    def status_column(name, missing=math.nan):
        return np.array([missing if s is None else float(getattr(s, name)) for s in statuses])

    return Block(
        t=np.array([s.t for s in samples], float), omega=np.array([s.omega for s in samples], float),
        setpoint=np.array([s.setpoint for s in samples], float), omega_s=np.array([s.omega_s for s in samples]),
        alpha=np.array([s.alpha for s in samples], float), body=np.array([s.body for s in samples], float),
        m_el=np.array([s.m_el for s in samples], float), phi=np.array([s.phi for s in samples], float),
        point=np.array([s.point_position for s in samples], float),
        state=np.array([-1 if s is None else STATES.index(str(getattr(s.state, "value", s.state)))
                        for s in statuses]),
        slip_count=status_column("slip_count", 0), mean_omega=status_column("omega"),
        delta_m_load=status_column("delta_m_load"), m_sync_max=status_column("m_sync_max"),
        margin=status_column("margin"), phase_lag=status_column("phase_lag"),
        status=next((s for s in reversed(statuses) if s is not None), None))


_BODY = [ROW.x_c, ROW.y_c, ROW.z_c, ROW.psi, ROW.theta, ROW.phi]


def block_of_rows(rows: np.ndarray, predict, point_p) -> Block:
    """A Block of the compiled path's rows (batch.ROW_FIELDS), with the run's estimator's ``prediction``
    (vibsync-sim)."""
    body = rows[:, _BODY]
    return Block(
        t=rows[:, ROW.t], omega=rows[:, [ROW.omega1, ROW.omega2]], setpoint=rows[:, ROW.setpoint],
        omega_s=rows[:, ROW.omega_s], alpha=rows[:, ROW.alpha], body=body, m_el=rows[:, [ROW.m_el1, ROW.m_el2]],
        phi=rows[:, [ROW.phi1, ROW.phi2]], point=kinematics.body_point_positions(point_p, body),
        state=rows[:, ROW.state].astype(np.int64), slip_count=rows[:, ROW.slip_count].astype(np.int64),
        mean_omega=rows[:, ROW.omega], delta_m_load=rows[:, ROW.delta_m_load], m_sync_max=rows[:, ROW.m_sync_max],
        margin=rows[:, ROW.margin], phase_lag=rows[:, ROW.phase_lag], predict=predict)


def time_column(rr, times: np.ndarray):
    """The sim_time index, rounded to whole nanoseconds (rerun truncates t * 1e9 itself)."""
    nanoseconds = np.round(np.asarray(times, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=nanoseconds.astype("timedelta64[ns]"))


def send_plots(rr, recording, times: np.ndarray, values: np.ndarray, plots: dict) -> None:
    """One send_columns per plot entity; ``values`` holds the plots' lines side by side."""
    index = [time_column(rr, times)]
    first = 0
    for path, plot in plots.items():
        width = len(plot.lines)
        block = np.ascontiguousarray(values[:, first:first + width])
        first += width
        recording.send_columns(path, indexes=index,
                               columns=rr.Scalars.columns(scalars=block.ravel()).partition([width] * len(block)))


class LiveView:
    """The sender thread's side of the live view: segments, the trail of P, the amplitude windows, the last
    state and slip count, the active faults and the recent events; ``send_block``, ``event`` and
    ``set_faults`` turn them into Rerun data (times in model seconds; the segment offset is added here)."""

    def __init__(self, rr, recording, parameters: Parameters, point_p, options):
        self.rr, self.recording, self.options = rr, recording, options
        self.geometry = Geometry(parameters, point_p, options)
        self.rated_torque = parameters.motor.rated_torque       # M_n of c = M_sync,max / M_n (eq 4.4)
        self.pole_pairs = parameters.motor.pole_pairs
        self.segment, self.offset = 1, 0.0
        self.model_until = self.sent_until = -math.inf
        self.faults, self.maintenance_margin, self.static_maintenance_margin = (), math.nan, math.nan
        self.recent: deque = deque(maxlen=text.RECENT_EVENTS)
        self._restart()

    def _restart(self) -> None:
        self.trail_t, self.trail_p = np.empty(0), np.empty((0, 3))
        self.last_slot = -math.inf
        self.amplitudes = RevolutionAmplitudes()
        self.last_state: int | None = None
        self.last_slips: int | None = None

    # --- entry points -----------------------------------------------------------------------
    def send_block(self, block: Block) -> None:
        if not len(block.t):
            return
        if block.t[0] < self.model_until:
            self._new_segment()
        rr, rec = self.rr, self.recording
        times = block.t + self.offset
        self.model_until, self.sent_until = float(block.t[-1]), float(times[-1])
        send_plots(rr, rec, times, block.plot_values(), SAMPLE_PLOTS)
        rec.send_columns("plots/phase/alpha", indexes=[time_column(rr, times)],
                         columns=rr.SeriesPoints.columns(colors=_STATE_COLORS[block.state]))
        end_times, amplitudes = self.amplitudes.add(block.t, block.phi[:, 0], MILLI * block.body[:, [0, 1, 3]])
        if len(end_times):
            send_plots(rr, rec, end_times + self.offset, amplitudes, AMPLITUDE_PLOTS)
        known = block.state >= 0
        if known.any():
            send_plots(rr, rec, times[known], np.column_stack([np.abs(block.delta_m_load), block.m_sync_max])[known],
                       STATUS_PLOTS)
        for t, level, line in sorted(self._status_events(block)):
            self.event(t, line, level)
        self._send_scene(block)
        panels = self._panels(block)
        if panels:
            rec.send_columns(STATUS, indexes=[time_column(rr, np.array([t for t, _ in panels]) + self.offset)],
                             columns=rr.TextDocument.columns(text=[text.status_markdown(v) for _, v in panels],
                                                             media_type=["text/markdown"] * len(panels)))

    def event(self, t: float, line: str, level: str) -> None:
        """A line in the event log at model time t, and the recent-events panel from then on."""
        rr, t = self.rr, t + self.offset
        self.recording.send_columns(EVENTS, indexes=[time_column(rr, np.array([t]))],
                                    columns=rr.TextLog.columns(text=[line], level=[level]))
        self.recent.append((t - self.offset, self.segment, level, line))
        self.recording.set_time(TIMELINE, duration=t)
        self.recording.log(RECENT, rr.TextDocument(text.recent_markdown(self.recent), media_type="text/markdown"))

    def set_faults(self, t: float, active: tuple, maintenance_margin: float, static_margin: float) -> None:
        """The faults in effect from model time t, the look-ahead's maintenance margin and the analysis' static
        one [N m] (nan: none)."""
        if tuple(active) != self.faults:
            state = "starting" if self.last_state is None else STATES[self.last_state]
            self.event(t, text.fault_text(tuple(active), maintenance_margin, static_margin, state),
                       "WARN" if active else "INFO")
        self.faults = tuple(active)
        self.maintenance_margin, self.static_maintenance_margin = float(maintenance_margin), float(static_margin)

    # --- internals --------------------------------------------------------------------------
    def _new_segment(self) -> None:
        """A reset: the next block starts SEGMENT_GAP after this segment, with the plots cleared in between."""
        rr, rec = self.rr, self.recording
        start = self.sent_until + SEGMENT_GAP
        rec.set_time(TIMELINE, duration=self.sent_until + 0.5 * SEGMENT_GAP)
        rec.log("plots", rr.Clear(recursive=True))
        self.segment += 1
        self.offset = start
        self._restart()
        self.event(0.0, f"reset: segment {self.segment} starts, model time 0 s at {start:.1f} s of the timeline",
                   "INFO")

    def _status_events(self, block: Block) -> list[tuple[float, str, str]]:
        """(t, level, text) for each change of the estimator's state and for the slips of the block."""
        rows = np.flatnonzero(block.state >= 0)
        if not rows.size:
            return []
        codes, slips = block.state[rows], block.slip_count[rows]
        events = []
        previous = np.concatenate([[codes[0] if self.last_state is None else self.last_state], codes[:-1]])
        cause = f" (fault active: {', '.join(self.faults)})" if self.faults else ""
        for i in np.flatnonzero(codes != previous).tolist():
            k = rows[i]
            events.append((float(block.t[k]), "INFO", text.state_change_text(
                STATES[int(previous[i])], STATES[int(codes[i])], block.mean_omega[k], block.delta_m_load[k],
                block.m_sync_max[k]) + cause))
        before = int(slips[0]) if self.last_slips is None else self.last_slips
        if slips[-1] > before:
            k = rows[int(np.argmax(slips > before))]
            events.append((float(block.t[k]), "WARN", text.slip_text(
                before + 1, int(slips[-1]), block.mean_omega[k], block.delta_m_load[k], block.m_sync_max[k]) + cause))
        self.last_state, self.last_slips = int(codes[-1]), int(slips[-1])
        return events

    def _panels(self, block: Block) -> list[tuple[float, text.PanelValues]]:
        """(model t, panel) of the Status panel: at the block's end from its status (records), or every
        batch_period of the rows and at their end, from the rows and the estimator's prediction."""
        motor_off = any(fault.startswith("motor_supply") for fault in self.faults)
        common = dict(segment=self.segment, faults=self.faults, maintenance_margin=self.maintenance_margin,
                      static_maintenance_margin=self.static_maintenance_margin, pole_pairs=self.pole_pairs)
        if block.status is not None:
            s, k = block.status, len(block.t) - 1
            return [(float(block.t[k]), text.PanelValues(
                t=float(block.t[k]), omega1=float(block.omega[k, 0]), omega2=float(block.omega[k, 1]),
                setpoint=float(block.setpoint[k]), state=str(getattr(s.state, "value", s.state)),
                predicted_state=str(s.predicted_state), phase_lag=float(s.phase_lag),
                delta_m_load=float(s.delta_m_load), m_sync_max=_number(s.m_sync_max),
                margin=math.nan if motor_off else _number(s.margin), slip_count=int(s.slip_count),
                c_factor=_number(s.c_factor), machine_class=str(s.machine_class),
                nearest_transition=_number(s.nearest_transition), **common))]
        if block.predict is None:
            return []
        slots = np.floor(block.t / self.options.batch_period + 1e-9)
        at = sorted(set(np.flatnonzero(np.diff(slots) > 0).tolist()) | {len(block.t) - 1})
        panels = []
        for k in at:
            predicted, nearest = block.predict(float(block.mean_omega[k]))
            c = float(block.m_sync_max[k]) / self.rated_torque
            panels.append((float(block.t[k]), text.PanelValues(
                t=float(block.t[k]), omega1=float(block.omega[k, 0]), omega2=float(block.omega[k, 1]),
                setpoint=float(block.setpoint[k]), state=STATES[int(block.state[k])], predicted_state=predicted,
                phase_lag=float(block.phase_lag[k]), delta_m_load=float(block.delta_m_load[k]),
                m_sync_max=float(block.m_sync_max[k]), margin=math.nan if motor_off else float(block.margin[k]),
                slip_count=int(block.slip_count[k]), c_factor=c, machine_class=analysis.machine_class(c),
                nearest_transition=float(nearest), **common)))
        return panels

    def _send_scene(self, block: Block) -> None:
        """The 3D frames of the block: the first sample in each 1/scene_rate slot of model time."""
        frames, self.last_slot = frame_indices(block.t, self.options.scene_rate, self.last_slot)
        all_t = np.concatenate([self.trail_t, block.t])
        all_p = np.concatenate([self.trail_p, block.point])
        keep = all_t >= all_t[-1] - self.options.trail_duration - 1e-9
        self.trail_t, self.trail_p = all_t[keep], all_p[keep]
        if not frames.size:
            return
        trails = self.geometry.trails(all_t, all_p, frames + len(all_t) - len(block.t))
        self.geometry.send_scene(self.rr, self.recording, block.t[frames] + self.offset, block.body[frames],
                                 block.phi[frames], block.omega[frames], trails, _STATE_COLORS[block.state[frames]])


def frame_indices(t: np.ndarray, rate: float, last_slot: float) -> tuple[np.ndarray, float]:
    """(indices of the samples drawn as 3D frames, the last slot): the first sample in each 1/rate slot of t,
    slots counted from t = 0 (``rate`` frames per second at any sample rate above it); ``last_slot``: that
    of the block before (-inf at the start)."""
    slots = np.floor(t * rate + 1e-9)
    return np.flatnonzero(np.diff(slots, prepend=last_slot) > 0), float(slots[-1])


def _number(value) -> float:
    """A status field as float; NaN where the estimator has no value yet (None)."""
    return math.nan if value is None else float(value)


class Geometry:
    """The drawn trough, rotors, exciting force and trail of P (eqs 2.1, 2.3)."""

    def __init__(self, parameters: Parameters, point_p, options):
        c = parameters.conveyor
        self.options = options
        self.point_p = np.asarray(point_p, dtype=float).reshape(3)
        self.axes = np.array([[c.zeta10, c.xi10, c.eta10], [-c.zeta10, c.xi10, c.eta10]])
        self.unbalance = c.m_w * c.e        # [kg m] of one vibrator
        self.drawn_radius = c.e * options.rotor_scale

    def trails(self, t: np.ndarray, points: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """The drawn paths of P (frames x n x 3) over the trail_duration up to each sample in ``frames``:
        displacement_scale times its motion about P's drawn place, shortened (same shape) where it would reach
        further than trail_reach from P [m]. A shorter path repeats its first point (that draws nothing)."""
        options = self.options
        first = np.searchsorted(t, t[frames] - options.trail_duration - 1e-9)
        length = int(np.max(frames - first)) + 1
        index = np.maximum(frames[:, None] - np.arange(length)[::-1], first[:, None])
        relative = points[index] - points[frames][:, None, :]
        reach = options.displacement_scale * np.max(np.linalg.norm(relative, axis=2), axis=1)
        scale = options.displacement_scale * np.minimum(1.0, options.trail_reach / np.maximum(reach, 1e-300))
        anchor = self.point_p + options.displacement_scale * (points[frames] - self.point_p)
        return anchor[:, None, :] + scale[:, None, None] * relative

    def send_scene(self, rr, recording, times, body, phi, omega, trails, colors) -> None:
        """The 3D frames: trough pose and colour (the state's), eccentric masses, cranks, force, trail of P."""
        index = [time_column(rr, times)]
        options, frames = self.options, len(times)
        recording.send_columns(TROUGH, indexes=index, columns=rr.Transform3D.columns(
            translation=options.displacement_scale * body[:, :3],
            quaternion=_quaternions(options.rotation_scale * body[:, [5, 4, 3]])))
        recording.send_columns(f"{TROUGH}/body", indexes=index, columns=rr.Boxes3D.columns(colors=colors))
        masses = self.mass_positions(phi)
        recording.send_columns(f"{TROUGH}/rotors/masses", indexes=index, columns=rr.Points3D.columns(
            positions=masses.reshape(-1, 3)).partition([2] * frames))
        cranks = np.stack([np.broadcast_to(self.axes, masses.shape), masses], axis=2)   # frames x 2 x 2 x 3
        recording.send_columns(f"{TROUGH}/rotors/cranks", indexes=index, columns=rr.LineStrips3D.columns(
            strips=cranks.reshape(-1, 2, 3)).partition([2] * frames))
        origin = self.axes.mean(axis=0)
        recording.send_columns(f"{TROUGH}/force", indexes=index, columns=rr.Arrows3D.columns(
            vectors=options.force_scale * exciting_force(phi, omega, self.unbalance),
            origins=np.tile(origin, (frames, 1))))
        recording.send_columns(f"{SCENE}/trail", indexes=index, columns=rr.LineStrips3D.columns(
            strips=trails).partition([1] * frames))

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
        # the outline's colour is the state's, per frame (send_scene): a static colour would shadow it
        recording.log(f"{TROUGH}/body", rr.Boxes3D(half_sizes=[half], fill_mode="MajorWireframe", radii=[0.004]),
                      static=True)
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
